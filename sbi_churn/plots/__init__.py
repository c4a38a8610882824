"""Figures as PNG: matplotlib's object-oriented API on the Agg canvas, imported lazily.

Every plotting function builds a :class:`matplotlib.figure.Figure` without pyplot (so it never
changes the user's backend or opens windows), returns it, and saves it when given a path.
"""
