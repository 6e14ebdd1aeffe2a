"""Reporting: figures and the reproduction of the paper's section 6 (imported by the CLI only)."""
