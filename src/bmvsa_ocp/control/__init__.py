"""Controllers behind one interface (`control.base.Controller`): the paper's, the NMPC, the
passive joint, and the observers they share."""
