"""Offline synthesis of sensor data from mocap: what eight strapped-on accelerometers would have
read during a take (physics, mounting, error profiles, fist strikes), recorded through the
simulated controllers, and the alignment of real recordings with their take."""
