"""ridelab's version (one place: the package metadata reads it from here)."""

__all__: list[str] = []  # internal: no public names (see the API reference)

__version__ = "0.1.0"
