"""Simulated physics: robot, tissue, force sensor (SI units: m, N, s, kg)."""
