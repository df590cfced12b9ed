"""delis: find and name the objects in a LiDAR scan.

Classical segmentation (ground removal, range crop, KD-tree radius graph or HDBSCAN) followed
by a PointNet classifier, for KITTI-format data. See README.md.
"""

__version__ = "0.1.0"
