"""Closed-loop simulation: simulation files, the plant and the loop, the limit monitor, figures of
merit, felt stiffness, and the tables and report of a run."""
