"""Mounting calibration: how each strap sits on its bone, found from still poses."""
