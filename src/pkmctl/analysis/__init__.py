"""Analyses: the stability bounds of section 5."""
