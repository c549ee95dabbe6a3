"""Tests of biped_opt.experiments (the runners, some through their commands)."""
