"""Transports: anything that reads and writes one Wii Remote report ``[report_id, payload...]``."""
