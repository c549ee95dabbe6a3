"""Tests of biped_opt.sim."""
