"""Tests for biped_opt.hostdevices: the host-device count asked of XLA is BIPED_OPT_HOST_DEVICES,
else one per core; a bad value is a one-line error naming it; an XLA_FLAGS count wins. Only the
environment variables are read and written here (JAX started long ago in this process, so
nothing takes effect): that a command's JAX gets the count, and that a bad count is one line and
exit 2, is tests/sim/test_sharding.py's, in subprocesses."""
import os

import pytest

from biped_opt import hostdevices


@pytest.fixture
def env(monkeypatch):
    """No count asked for and no XLA_FLAGS; the test sets what it needs."""
    monkeypatch.delenv(hostdevices.ENV, raising=False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    return monkeypatch


def test_the_default_is_one_device_per_core(env):
    assert hostdevices.requested() == (os.cpu_count() or 1)
    env.setattr(os, "cpu_count", lambda: None)  # os.cpu_count may not know
    assert hostdevices.requested() == 1


@pytest.mark.parametrize("raw, n", [("1", 1), ("3", 3), ("64", 64)])
def test_the_variable_sets_the_count(env, raw, n):
    env.setenv(hostdevices.ENV, raw)
    assert hostdevices.requested() == n


@pytest.mark.parametrize("raw", ["two", "0", "-1", "1.5", "", "2x"])
def test_a_bad_count_is_a_one_line_error_naming_it(env, raw):
    env.setenv(hostdevices.ENV, raw)
    with pytest.raises(ValueError) as e:
        hostdevices.requested()
    assert str(e.value).startswith(f"{hostdevices.ENV}={raw!r} must be a whole number >= 1")
    assert "\n" not in str(e.value)
    hostdevices.configure()  # left for the command to report: configure asks for nothing
    assert "XLA_FLAGS" not in os.environ


def test_configure_asks_xla_for_the_count_keeping_other_flags(env):
    env.setenv(hostdevices.ENV, "3")
    env.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
    hostdevices.configure()
    assert os.environ["XLA_FLAGS"] == ("--xla_cpu_use_fusion_emitters=false "
                                       "--xla_force_host_platform_device_count=3")
    hostdevices.configure()  # a second call adds nothing
    assert os.environ["XLA_FLAGS"].count(hostdevices.FLAG) == 1


def test_one_device_needs_no_flag_and_an_explicit_xla_count_wins(env):
    env.setenv(hostdevices.ENV, "1")
    hostdevices.configure()
    assert "XLA_FLAGS" not in os.environ
    env.setenv(hostdevices.ENV, "4")
    env.setenv("XLA_FLAGS", f"{hostdevices.FLAG}=2")
    hostdevices.configure()
    assert os.environ["XLA_FLAGS"] == f"{hostdevices.FLAG}=2"
