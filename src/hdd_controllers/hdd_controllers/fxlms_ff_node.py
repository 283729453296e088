"""FxLMS feedforward node (managed): measured base acceleration and PES of sample k in, command of k out;
the weights on /fxlms_ff/weights.

The node is the generic controller node made from the ``fxlms_ff`` declaration
(:mod:`hdd_controllers.plugins`); this module only gives it its console script.
"""
import sys

from hdd_common.controller_node import controller_main


def main(args=None):
    return controller_main("fxlms_ff", args)


if __name__ == "__main__":
    sys.exit(main())
