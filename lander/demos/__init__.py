"""Optimal-control demonstrations: the CasADi problems and their closed-loop tracking."""
