"""capsule_ros: a vibro-impact capsule robot crossing intestinal folds, in ROS 2."""
__version__ = '0.1.0'
