"""Gymnasium environments of tinav: ``tinav/VLNCE-v0`` and ``tinav/VLNCE-Waypoint-v0``."""
