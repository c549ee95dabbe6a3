"""Tests of biped_opt.problems."""
