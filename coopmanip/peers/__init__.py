"""Peer simulators measured beside coopmanip by ``coopmanip bench`` (each a standalone script
run by the peer's own interpreter)."""
