"""The live browser viewer: the pose stream drawn in 3-D, served from the package (no CDN).

:mod:`wiimocapd.viewer.server` bridges the daemon's ZeroMQ stream to a page over server-sent
events from a stdlib HTTP server on loopback; ``static/`` holds the page, a hand-written canvas
renderer (orbit, floor grid, rate, seq gaps, missing and stale sensors, acceleration plots).
"""
