"""valve-life service: a thin FastAPI layer over :mod:`engine`."""

__version__ = "0.5.0"
