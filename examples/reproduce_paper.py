"""Reproduce the paper's Tables I-VII and the time table.

    python examples/reproduce_paper.py                                # the embedded synthetic roundabout
    python examples/reproduce_paper.py --data-root ../shared/interaction --out results/paper

On a real INTERACTION root the defaults are the paper's: NID on DR_USA_Roundabout_SR, ID on
DR_USA_Roundabout_FT, every other roundabout of the root as unseen. Every registered method
(irl.available_methods(), e.g. through --plugin MODULE) is compared on the same samples. Same as `smirl compare`.
"""
import sys

from irl.cli import main

if __name__ == "__main__":
    sys.exit(main(["compare", *sys.argv[1:]]))
