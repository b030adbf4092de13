"""Bit-exact numpy golden model of the VISA+ shading datapath, and its float64 references."""
