"""Verification support shared by the Amaranth-simulator tests and the cocotb benches."""
