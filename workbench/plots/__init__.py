"""Figures. One module per area; functions take data (and an optional ax/fig) and return the figure."""
