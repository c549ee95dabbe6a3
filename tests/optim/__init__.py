"""Tests of biped_opt.optim, on problems with known answers (tests/optim_problems.py)."""
