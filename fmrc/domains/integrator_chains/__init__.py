"""Scaling chains of integrators (section 6 of the 2016 rules)."""
