"""Figures and HTML reports of one trial and of many."""
