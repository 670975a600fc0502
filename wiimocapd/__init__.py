"""wiimocapd: full-body motion capture from four Wii Remotes and four Nunchuks."""

__version__ = "0.1.0"
