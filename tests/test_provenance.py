"""Tests for biped_opt.provenance: the environment record of every config.json names the device,
the backend, the device count, the float precision and the numerical packages' installed
versions; the device name counts several devices."""
import importlib.metadata as md
import json

import jax
import numpy as np

from biped_opt import provenance


def test_the_environment_names_the_device_precision_and_package_versions():
    with jax.enable_x64(False):  # JAX's default, which the package keeps
        env = provenance.environment()
    assert set(env) == {"device", "backend", "devices", "precision", "versions"}
    assert env["backend"] == jax.devices()[0].platform
    assert env["devices"] == jax.device_count() >= 1
    assert env["device"] == provenance.device_name()
    assert env["precision"] == "float32"
    assert list(env["versions"]) == list(provenance.VERSIONED)
    assert env["versions"]["jax"] == jax.__version__
    assert env["versions"]["numpy"] == np.__version__
    for name in ("jaxlib", "mujoco", "mujoco-mjx", "evosax", "optax"):
        assert env["versions"][name] == md.version(name)
    assert json.loads(json.dumps(env)) == env  # what config.json stores, as it is


def test_the_precision_follows_x64():
    with jax.enable_x64(True):
        assert provenance.environment()["precision"] == "float64"


def test_a_package_that_is_not_installed_has_no_version(monkeypatch):
    monkeypatch.setattr(provenance, "VERSIONED", ("numpy", "no-such-package-biped-opt"))
    assert provenance.environment()["versions"] == {"numpy": np.__version__,
                                                    "no-such-package-biped-opt": None}


def test_the_device_name_is_the_kind_counted_over_several_devices(monkeypatch):
    kind = jax.devices()[0].device_kind
    monkeypatch.setattr(jax, "device_count", lambda: 1)
    assert provenance.device_name() == kind  # "cpu" for the suite
    monkeypatch.setattr(jax, "device_count", lambda: 8)
    assert provenance.device_name() == f"8x {kind}"
