"""Tests of biped_opt.viz."""
