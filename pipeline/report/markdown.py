"""Markdown of the stage reports: the one way a number goes into a table cell."""


def number(value, digits=4):
    """``value`` to ``digits`` significant digits (``%g``), or an empty cell for None."""
    return "" if value is None else f"{value:.{digits}g}"
