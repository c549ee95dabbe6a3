"""The force laws against direct NumPy evaluations of the paper's equations."""
import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.sim import forces


def eq5_vertical_numpy(height, height_rate, k=2.5e5, b=3.3, unit=0.04, vunit=1.0):
    """Eq. (5) as printed: G_y = -2.5e5 y^3 (1 - 3.3 y'), y the (negative) height in `unit`."""
    y = np.minimum(height, 0.0) / unit
    g = -k * y**3 * (1 - b * height_rate / vunit)
    return np.where(height < 0, np.maximum(g, 0.0), 0.0)


def test_ground_normal_matches_eq5():
    rng = np.random.default_rng(0)
    h = rng.uniform(-0.004, 0.002, 500)
    hd = rng.uniform(-0.5, 0.5, 500)
    got = np.asarray(forces.ground_normal(jnp.asarray(-h), jnp.asarray(-hd), 2.5e5, 3.3, 0.04, 1.0))
    want = eq5_vertical_numpy(h, hd)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    # A point 1 mm deep at rest carries 2.5e5 (1/40)^3 = 3.906 N: a quarter of the robot's weight
    # per contact is carried at about 1 mm of sink under this reading of the units.
    g1 = float(forces.ground_normal(jnp.float32(0.001), jnp.float32(0.0), 2.5e5, 3.3, 0.04, 1.0))
    assert abs(g1 - 3.90625) < 1e-3
    # Above the ground there is no force, and the ground never pulls on a point leaving fast.
    assert float(forces.ground_normal(jnp.float32(-0.001), jnp.float32(0.0), 2.5e5, 3.3, 0.04, 1.0)) == 0.0
    assert float(forces.ground_normal(jnp.float32(0.001), jnp.float32(-5.0), 2.5e5, 3.3, 0.04, 1.0)) == 0.0


def test_springs_never_push_and_follow_eq2():
    rng = np.random.default_rng(1)
    L = jnp.asarray(rng.uniform(0.05, 0.2, 1000))
    Ld = jnp.asarray(rng.uniform(-2, 2, 1000))
    K = jnp.asarray(rng.uniform(0, 2e4, 1000))
    D = jnp.asarray(rng.uniform(0, 20, 1000))
    N = jnp.asarray(rng.uniform(0.05, 0.2, 1000))
    s = jnp.asarray(rng.uniform(0, 0.02, 1000))
    T = np.asarray(forces.spring_tension(L, Ld, K, D, N, s))
    x = np.asarray(L - s)
    assert (T >= 0).all()
    slack = x <= np.asarray(N)
    assert (T[slack] == 0).all()
    taut = ~slack
    want = np.maximum(np.asarray(K) * (x - np.asarray(N)) + np.asarray(D) * np.asarray(Ld), 0)
    np.testing.assert_allclose(T[taut], want[taut], rtol=1e-5, atol=1e-5)


def test_printed_springs_follow_eq2_as_printed_and_push_below_n():
    # Eq. (2) as printed: K (x - N) - D x' (as tension: + D x') whenever x > 0, so a spring
    # shorter than N pushes; where not `printed` the tension spring's law is unchanged.
    rng = np.random.default_rng(2)
    n = 1000
    L, Ld = rng.uniform(0.05, 0.2, n), rng.uniform(-2, 2, n)
    K, D, N = rng.uniform(0, 2e4, n), rng.uniform(0, 20, n), rng.uniform(0.05, 0.2, n)
    s = np.where(np.arange(n) % 3 == 0, 0.0, rng.uniform(0, 0.1, n))
    printed = (np.arange(n) % 2).astype(float)
    T = np.asarray(forces.spring_tension(*map(jnp.asarray, (L, Ld, K, D, N, s, printed))))
    plain = np.asarray(forces.spring_tension(*map(jnp.asarray, (L, Ld, K, D, N, s))))
    x = L - s
    want = np.where(x > 0, K * (x - N) + D * Ld, 0.0)
    on = printed == 1
    np.testing.assert_allclose(T[on], want[on], rtol=1e-5, atol=1e-3)
    np.testing.assert_array_equal(T[~on], plain[~on])
    pushing = on & (x > 0) & (K * (x - N) + D * Ld < -1.0)
    assert pushing.sum() > 100 and (T[pushing] < 0).all()
    C = np.asarray(forces.spring_damping(*map(jnp.asarray, (L, Ld, K, D, N, s, printed))))
    np.testing.assert_allclose(C[on], np.where(x > 0, D, 0.0)[on], rtol=1e-6)


def test_stiction_holds_below_mu_stick_and_slides_above():
    gy = jnp.array([10.0, 10.0])
    # A point displaced 1 mm from its anchor at rest: 5000 N/m * 1 mm = 5 N < 0.75 * 10 N: sticks.
    fx, anchor, sliding = forces.ground_tangential(
        jnp.array([0.001, 0.003]), jnp.zeros(2), jnp.zeros(2), gy, 0.75, 0.55, 5000.0, 20.0)
    assert not bool(sliding[0]) and abs(float(fx[0]) + 5.0) < 1e-4 and float(anchor[0]) == 0.0
    # 3 mm: 15 N > 7.5 N: slides with mu_slide * G_y = 5.5 N against the displacement, and the
    # anchor is dragged so that the spring holds exactly that force.
    assert bool(sliding[1]) and abs(float(fx[1]) + 5.5) < 1e-4
    assert abs(float(anchor[1]) - (0.003 - 5.5 / 5000.0)) < 1e-7
    # Out of contact: no force, anchor follows the point.
    fx0, a0, s0 = forces.ground_tangential(jnp.array([0.2]), jnp.array([1.0]), jnp.array([0.0]),
                                           jnp.array([0.0]), 0.75, 0.55, 5000.0, 20.0)
    assert float(fx0[0]) == 0.0 and float(a0[0]) == jnp.float32(0.2) and not bool(s0[0])


def test_joint_stop_is_zero_inside_and_restoring_outside():
    q = jnp.array([-0.1, 0.5, 2.8])
    t = np.asarray(forces.joint_stop_torque(q, jnp.zeros(3), 0.0, 2.6, 50.0, 0.1))
    assert t[1] == 0.0
    assert abs(t[0] - 5.0) < 1e-5 and abs(t[2] + 10.0) < 1e-4


def test_damping_rates_are_the_forces_velocity_derivatives():
    """The implicit step's damping rates (forces.*_damping) are -d force / d velocity of the
    force laws, by autodiff, wherever the laws are differentiable."""
    rng = np.random.default_rng(3)
    n = 400
    L, Ld = rng.uniform(0.1, 0.2, n), rng.uniform(-1, 1, n)
    K, D, N, s = rng.uniform(0, 2e4, n), rng.uniform(0, 20, n), rng.uniform(0.1, 0.2, n), np.full(n, 0.001)
    dT = jax.vmap(jax.grad(lambda v, *a: forces.spring_tension(a[0], v, *a[1:]), argnums=0))(
        jnp.asarray(Ld), jnp.asarray(L), jnp.asarray(K), jnp.asarray(D), jnp.asarray(N), jnp.asarray(s))
    np.testing.assert_allclose(forces.spring_damping(L, Ld, K, D, N, s), dT, rtol=1e-5)
    depth, rate = rng.uniform(-0.001, 0.004, n), rng.uniform(-0.5, 0.5, n)
    dG = jax.vmap(jax.grad(lambda r, y: forces.ground_normal(y, r, 2.5e5, 3.3, 0.04, 1.0)))(
        jnp.asarray(rate), jnp.asarray(depth))
    np.testing.assert_allclose(forces.ground_normal_damping(depth, rate, 2.5e5, 3.3, 0.04, 1.0), dG,
                               rtol=1e-4, atol=1e-6)
    q, qd = rng.uniform(-1.5, 3.0, n), rng.uniform(-2, 2, n)
    dS = jax.vmap(jax.grad(lambda v, x: forces.joint_stop_torque(x, v, 0.0, 2.6, 50.0, 0.1)))(
        jnp.asarray(qd), jnp.asarray(q))
    np.testing.assert_allclose(forces.joint_stop_damping(q, qd, 0.0, 2.6, 0.1), -dS, atol=1e-7)
    assert float(np.max(forces.joint_stop_damping(q, qd, 0.0, 2.6, 0.1))) == np.float32(0.1)


def test_velocity_stiction_law_switches_on_the_feet_velocity():
    """Eq. (5) read literally: sliding while mu_slide |x'| > mu_stick, with G_x = mu_slide x' G_y
    against the motion; below that the anchor spring holds with no force cap."""
    mu_st, mu_sl, k_t, c_t, vu = 0.75, 0.55, 5000.0, 20.0, 0.1
    thr = mu_st / mu_sl * vu  # 0.136 m/s
    x = jnp.array([0.0, 0.0, 0.0, 0.0])
    vx = jnp.array([0.5 * thr, 2.0 * thr, -3.0 * thr, 0.5 * thr])
    anchor = jnp.array([-0.01, -0.01, 0.02, 0.0])
    gy = jnp.array([10.0, 10.0, 4.0, 0.0])
    fx, new_anchor, sliding = forces.ground_tangential_velocity(x, vx, anchor, gy, mu_st, mu_sl,
                                                                k_t, c_t, vu)
    fx, new_anchor, sliding = map(np.asarray, (fx, new_anchor, sliding))
    # world 0 sticks: the anchor spring holds -k (x - a) - c x' = -50 - 20 * 0.068, beyond the
    # force law's mu_stick G_y = 7.5 N (no cap under this law)
    np.testing.assert_allclose(fx[0], -k_t * 0.01 - c_t * float(vx[0]), rtol=1e-6)
    assert abs(fx[0]) > mu_st * 10.0 and not sliding[0] and new_anchor[0] == -0.01
    # worlds 1 and 2 slide, viscous in x' and against it; the anchor follows the point
    np.testing.assert_allclose(fx[1], -mu_sl * float(vx[1]) / vu * 10.0, rtol=1e-6)
    np.testing.assert_allclose(fx[2], -mu_sl * float(vx[2]) / vu * 4.0, rtol=1e-6)
    assert sliding[1] and sliding[2] and fx[1] < 0 < fx[2]
    np.testing.assert_array_equal(new_anchor[1:3], np.asarray(x[1:3]))
    # out of contact: no force, the anchor follows the point
    assert fx[3] == 0.0 and new_anchor[3] == 0.0 and not sliding[3]
