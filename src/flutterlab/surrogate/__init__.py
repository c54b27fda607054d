"""Surrogates: branch features on fixed grids and multi-output Kriging (thesis §4.2.4, §6.4)."""
