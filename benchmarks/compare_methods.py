"""make compare-methods' entry: `python -m biped_opt.compare_methods` under this script's name."""
import sys

from biped_opt.compare_methods import main

sys.exit(main(prog="python benchmarks/compare_methods.py"))
