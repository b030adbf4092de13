"""Amaranth 0.5 description of the VISA+ shading datapath: one hardware unit per module."""
