"""Feedback servo node (managed): PES reading of sample k in, DAC command of k out.

The node is the generic controller node made from the ``servo`` declaration
(:mod:`hdd_controllers.plugins`); this module only gives it its console script.
"""
import sys

from hdd_common.controller_node import controller_main


def main(args=None):
    return controller_main("servo", args)


if __name__ == "__main__":
    sys.exit(main())
