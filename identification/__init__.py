"""Identification: least-squares refits of the pam_casadi parameter set (not yet built)."""
