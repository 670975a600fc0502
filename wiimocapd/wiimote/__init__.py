"""wiimote package."""
