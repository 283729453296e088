"""Disturbance observer node (managed): PES of sample k and the servo's command of k-1 in, command of k out.

The node is the generic controller node made from the ``disturbance_observer`` declaration
(:mod:`hdd_controllers.plugins`); this module only gives it its console script.
"""
import sys

from hdd_common.controller_node import controller_main


def main(args=None):
    return controller_main("disturbance_observer", args)


if __name__ == "__main__":
    sys.exit(main())
