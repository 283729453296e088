"""Fixed IIR feedforward node (managed): measured base acceleration of sample k in, command of k out.

The node is the generic controller node made from the ``iir_ff`` declaration
(:mod:`hdd_controllers.plugins`); this module only gives it its console script.
"""
import sys

from hdd_common.controller_node import controller_main


def main(args=None):
    return controller_main("iir_ff", args)


if __name__ == "__main__":
    sys.exit(main())
