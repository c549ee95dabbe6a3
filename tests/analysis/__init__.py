"""Tests of biped_opt.analysis."""
