"""C code of the NMPC's step for a target (`bmvsa-ocp codegen`, docs/codegen.md)."""
