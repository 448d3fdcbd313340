"""The top layer: the command line (``cli``), the speed benchmark (``bench``), the accuracy evaluation against
the simulator's ground truth (``evaluation``) and terminal progress bars (``progress``). Nothing below imports it.
"""
