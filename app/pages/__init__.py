"""Pages: the data behind the plots and the fleet pages (presentation).

Gathers answers from :mod:`app.planning` and :mod:`app.prognosis` and hands
them to :mod:`app.plots` to draw. May import every service package below it.
"""
