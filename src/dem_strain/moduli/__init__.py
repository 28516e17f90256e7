"""Elastic moduli of bonded, non-rotating disk assemblies (Kruyt & Rothenburg 1996, eqs. 31-55)."""
