"""The two modes of the law by sigma, in the words the operator, the records and ROS use."""

MODE_NAMES = {0: "energy-saving", 1: "dexterous"}
"""sigma -> the mode's name."""
