"""Simulated physics: robot, tissue, force sensor (SI units inside: m, N, s, kg)."""

from .cleft import Cleft
from .fields import Disc, HeightMap, Polygon, StiffnessMap
from .robot import CartesianRobot
from .sensor import ForceSensor
from .tissue import Relaxation, Tissue

__all__ = ["HeightMap", "StiffnessMap", "Disc", "Polygon", "Cleft", "Tissue", "Relaxation", "CartesianRobot", "ForceSensor"]
