"""allogrid: allo-centric vs ego-centric dynamic occupancy grid prediction, reproducibly."""

__version__ = "0.1.0"
