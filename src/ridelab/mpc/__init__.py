"""Predictive control: the condensed constrained problem (`problem`) and its compiled active-set solver (`solver`)."""
