"""Figures: style, the paper's figures, maps."""
