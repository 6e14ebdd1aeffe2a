"""Foundation: eq. (6), the rigid body, the Remark 1 chain, mixing, hover linearisation."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cadc import QuadrotorParams
from cadc.models import (
    NominalPlant,
    RigidBodyPlant,
    actuate,
    from_flat_state,
    hover_linearisation,
    lumped_disturbance,
    nominal_dynamics,
    pseudo_to_wrench,
    rigid_body_dynamics,
    rk4_step,
    rotation_matrix,
    rotor_speeds_squared,
    to_flat_state,
    wrench_from_rotors,
    wrench_to_pseudo,
)

P = QuadrotorParams()
ZERO3 = np.zeros(3)


def _hover_input(p=P):
    return np.array([p.mass * p.gravity, 0.0, 0.0, 0.0])


def test_hover_is_equilibrium_of_both_models():
    x = np.zeros(12)
    x[0:3] = [1.0, -2.0, -5.0]
    x[8] = 0.7  # any yaw
    assert np.allclose(nominal_dynamics(x, _hover_input(), np.zeros(6), P), 0.0, atol=1e-14)
    s = from_flat_state(x)
    wrench = pseudo_to_wrench(x, _hover_input(), P)
    assert np.allclose(rigid_body_dynamics(s, wrench, ZERO3, ZERO3, P), 0.0, atol=1e-14)
    # and through the rotors: four equal speeds
    rotor_sq = rotor_speeds_squared(wrench, P)
    assert np.allclose(rotor_sq, rotor_sq[0])
    plant = RigidBodyPlant(P, x)
    for _ in range(100):
        plant.step(rotor_sq, ZERO3, ZERO3, 1e-3)
    assert np.allclose(plant.x, x, atol=1e-12)


def test_hover_linearisation_matches_finite_differences():
    A, B, Bd = hover_linearisation(P)
    x0 = np.zeros(12)
    u0 = _hover_input()
    d0 = np.zeros(6)
    h = 1e-6
    A_fd = np.column_stack(
        [
            (nominal_dynamics(x0 + h * e, u0, d0, P) - nominal_dynamics(x0 - h * e, u0, d0, P))
            / (2 * h)
            for e in np.eye(12)
        ]
    )
    B_fd = np.column_stack(
        [
            (nominal_dynamics(x0, u0 + h * e, d0, P) - nominal_dynamics(x0, u0 - h * e, d0, P))
            / (2 * h)
            for e in np.eye(4)
        ]
    )
    Bd_fd = np.column_stack(
        [
            (nominal_dynamics(x0, u0, d0 + h * e, P) - nominal_dynamics(x0, u0, d0 - h * e, P))
            / (2 * h)
            for e in np.eye(6)
        ]
    )
    assert np.allclose(A, A_fd, atol=1e-6)
    assert np.allclose(B, B_fd, atol=1e-6)
    assert np.allclose(Bd, Bd_fd, atol=1e-6)
    assert A[3, 7] == -P.gravity and A[4, 6] == P.gravity and B[5, 0] == -1 / P.mass


def test_rotation_is_ry_rx_rz():
    rng = np.random.default_rng(1)
    for _ in range(20):
        phi, theta, psi = rng.uniform(-1.5, 1.5, 3)
        Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
        Ry = np.array(
            [[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]]
        )
        Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
        assert np.allclose(rotation_matrix(np.array([phi, theta, psi])), Ry @ Rx @ Rz)


def _aggressive_pseudo_controls(t):
    """Roll and pitch swing beyond ±30°, yaw spins up; thrust varies by ±20 %."""
    return np.array(
        [
            P.mass * P.gravity * (1.0 + 0.2 * np.sin(t)),
            -0.6 * 4.0 * np.sin(2.0 * t),
            -0.65 * 1.7**2 * np.sin(1.7 * t + 0.3),
            0.5 * np.cos(t),
        ]
    )


def _aggressive_initial_state():
    x0 = np.zeros(12)
    x0[7] = 0.65 * np.sin(0.3)
    x0[9] = 0.6 * 2.0  # phi = 0.6 sin 2t
    x0[10] = 0.65 * 1.7 * np.cos(0.3)
    x0[11] = 0.8
    return x0


def test_rigid_body_through_remark1_chain_equals_eq6():
    x0 = _aggressive_initial_state()
    tol = dict(rtol=1e-12, atol=1e-12, method="DOP853")

    def f_nominal(t, x):
        return nominal_dynamics(x, _aggressive_pseudo_controls(t), np.zeros(6), P)

    def f_rigid(t, s):
        wrench = pseudo_to_wrench(to_flat_state(s), _aggressive_pseudo_controls(t), P)
        return rigid_body_dynamics(s, wrench, ZERO3, ZERO3, P)

    t_eval = np.linspace(0.0, 5.0, 501)
    nom = solve_ivp(f_nominal, (0, 5), x0, t_eval=t_eval, **tol)
    rb = solve_ivp(f_rigid, (0, 5), from_flat_state(x0), t_eval=t_eval, **tol)
    x_rb = np.array([to_flat_state(s) for s in rb.y.T])
    assert np.max(np.abs(np.rad2deg(nom.y[6]))) > 30 and np.max(np.abs(np.rad2deg(nom.y[7]))) > 30
    assert np.max(np.abs(nom.y[11])) > 0.5  # a yaw rate
    assert np.max(np.abs(x_rb[:, 0:3] - nom.y[0:3].T)) <= 1e-6
    assert np.max(np.abs(x_rb[:, 6:12] - nom.y[6:12].T)) <= 1e-6


def test_lumped_disturbance_matches_acceleration_difference():
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = rng.normal(size=12) * 0.5
        u = np.array([6.0, 1.0, -2.0, 0.5])
        force, torque = rng.normal(size=3), 0.1 * rng.normal(size=3)
        s = from_flat_state(x)
        wrench = pseudo_to_wrench(x, u, P)
        sdot_d = rigid_body_dynamics(s, wrench, force, torque, P)
        sdot_0 = rigid_body_dynamics(s, wrench, ZERO3, ZERO3, P)
        d = lumped_disturbance(x, force, torque, P)
        # translational: the accelerations differ by d_trans
        assert np.allclose(sdot_d[3:6] - sdot_0[3:6], d[0:3], atol=1e-12)
        # rotational: eta_ddot differs by d_rot; eta_ddot = Phi (Omega_dot - Psi_dot eta_dot)
        from cadc.models import euler_rate_matrix, euler_rate_matrix_dot

        Psi = euler_rate_matrix(x[6:9])
        Psid = euler_rate_matrix_dot(x[6:9], x[9:12])
        eta_dd = np.linalg.solve(Psi, sdot_d[9:12] - Psid @ x[9:12])
        assert np.allclose(eta_dd, u[1:4] + d[3:6], atol=1e-10)
        assert np.allclose(nominal_dynamics(x, u, d, P)[3:6], sdot_d[3:6], atol=1e-12)


def test_mixing_round_trips_and_pseudo_controls_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        wrench = np.array([rng.uniform(0, 15), *rng.normal(size=3) * 0.1])
        assert np.allclose(wrench_from_rotors(rotor_speeds_squared(wrench, P), P), wrench)
        x = rng.normal(size=12) * 0.4
        u = rng.normal(size=4)
        assert np.allclose(wrench_to_pseudo(x, pseudo_to_wrench(x, u, P), P), u)


def test_saturation_clips_and_is_reported():
    x = np.zeros(12)
    out = actuate(x, np.array([30.0, 0.0, 0.0, 0.0]), P)  # beyond 4 rho w_max^2 = 17.28 N
    assert out.saturated
    assert np.all(out.rotor_sq_applied <= P.max_rotor_speed**2)
    assert out.u_applied[0] == pytest.approx(P.max_thrust)
    assert out.u_commanded[0] == 30.0
    out = actuate(x, np.array([0.0, 500.0, 0.0, 0.0]), P)  # needs negative rotor speeds^2
    assert out.saturated and np.all(out.rotor_sq_applied >= 0.0)
    out = actuate(x, _hover_input(), P)
    assert not out.saturated
    assert np.allclose(out.u_applied, out.u_commanded)


def test_free_fall_with_zero_thrust_falls_at_g():
    x0 = np.zeros(12)
    for plant in (RigidBodyPlant(P, x0), NominalPlant(P, x0)):
        for _ in range(1000):
            x = plant.step(np.zeros(4), ZERO3, ZERO3, 1e-3)
        assert x[2] == pytest.approx(0.5 * P.gravity, rel=1e-9)
        assert x[5] == pytest.approx(P.gravity, rel=1e-9)


def test_rk4_is_fourth_order():
    f = lambda x: -x  # noqa: E731
    errs = []
    for dt in (0.1, 0.05):
        x = np.array([1.0])
        for _ in range(round(1.0 / dt)):
            x = rk4_step(f, x, dt)
        errs.append(abs(x[0] - np.exp(-1.0)))
    assert errs[0] / errs[1] == pytest.approx(16, rel=0.1)


def test_plants_agree_with_held_rotor_speeds():
    x0 = _aggressive_initial_state()
    rb, nom = RigidBodyPlant(P, x0), NominalPlant(P, x0)
    force, torque = np.array([0.3, -0.2, 0.1]), np.array([0.01, 0.0, -0.01])
    for k in range(200):
        out = actuate(rb.x, _aggressive_pseudo_controls(k * 1e-3), P)
        rb.step(out.rotor_sq_applied, force, torque, 1e-3)
        out = actuate(nom.x, _aggressive_pseudo_controls(k * 1e-3), P)
        nom.step(out.rotor_sq_applied, force, torque, 1e-3)
    # the two differ only in what is held over a step (rotor speeds vs pseudo-controls)
    assert np.max(np.abs(rb.x[0:3] - nom.x[0:3])) < 1e-4


def test_actuate_unsaturated_reports_every_stage():
    # rotor speeds^2 (0.5, 4e5, 5e5, 6e5): inside [0, w_max^2] though one is below 1
    x = np.zeros(12)
    x[6:12] = [0.1, -0.2, 0.3, 0.5, -0.4, 0.2]
    rotor = np.array([0.5, 4e5, 5e5, 6e5])
    wrench = P.mixing @ rotor
    u = wrench_to_pseudo(x, wrench, P)
    out = actuate(x, u, P)
    assert not out.saturated
    np.testing.assert_allclose(out.rotor_sq_commanded, rotor, rtol=1e-9, atol=1e-6)
    np.testing.assert_array_equal(out.rotor_sq_applied, out.rotor_sq_commanded)
    np.testing.assert_allclose(out.wrench_commanded, wrench, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(out.wrench_applied, out.wrench_commanded)
    np.testing.assert_array_equal(out.u_applied, u)
    np.testing.assert_array_equal(out.u_commanded, u)
    # integer commands come back as floats, copies of the input
    ints = np.array([5, 0, 0, 0])
    out = actuate(np.zeros(12), ints, P)
    assert out.u_commanded.dtype == np.float64 and out.u_applied.dtype == np.float64
    assert out.u_commanded is not ints and out.u_applied is not out.u_commanded


def test_lumped_disturbance_is_six_long():
    x = np.zeros(12)
    d = lumped_disturbance(x, np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3]), P)
    assert d.shape == (6,)
    np.testing.assert_allclose(d, [2.0, 4.0, 6.0, *(np.array([0.1, 0.2, 0.3]) / np.diag(P.J))])


def test_pseudo_controls_read_the_leading_entries_only():
    # an augmented state (x then more) and longer inputs: only x[0:12], u[0:4], wrench[0:4] count
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=12) * 0.4, rng.normal(size=4)
    w = pseudo_to_wrench(x, u, P)
    np.testing.assert_array_equal(pseudo_to_wrench(np.append(x, 9.0), np.append(u, 9.0), P), w)
    back = wrench_to_pseudo(x, w, P)
    np.testing.assert_array_equal(wrench_to_pseudo(np.append(x, 9.0), np.append(w, 9.0), P), back)


def _drag_case():
    from cadc.models.drag import DragModel, rotor_positions

    drag = DragModel(
        np.array([5e-3, 5e-3, 1e-2]), np.array([1.19e-4, 1.19e-4, 2.32e-4]), rotor_positions(0.22)
    )
    x = np.array([0.1, -0.2, -1.0, 3.0, -2.0, 0.5, 0.1, -0.15, 0.4, 0.3, -0.2, 0.1])
    F, M = np.array([0.2, -0.1, 0.3]), np.array([1e-3, -2e-3, 5e-4])
    wind, speeds = np.array([4.0, 1.0, -0.5]), np.array([700.0, 720.0, 690.0, 710.0])
    return drag, x, F, M, wind, speeds


def test_plants_add_the_drag_of_the_airspeed_to_the_disturbance():
    from cadc.models import from_flat_state
    from cadc.models.drag import body_drag
    from cadc.models.plants import held_drag, plant_derivative

    drag, x, F, M, wind, speeds = _drag_case()
    s = from_flat_state(x)
    wrench = np.array([6.0, 1e-3, -1e-3, 2e-4])
    for w, r in ((wind, speeds), (None, None)):
        fd = body_drag(s, np.zeros(3) if w is None else w, np.zeros(4) if r is None else r, drag)
        assert np.abs(fd).max() > 1e-3  # the drag is felt
        expected = rigid_body_dynamics(s, wrench, F + fd[:3], M + fd[3:], P)
        np.testing.assert_allclose(
            plant_derivative(s, wrench, F, M, P, drag, w, r), expected, rtol=1e-14, atol=1e-15
        )
        force, torque = held_drag(x, F, M, drag, w, r)
        np.testing.assert_allclose(np.concatenate([force, torque]), np.concatenate([F, M]) + fd)
    # the plants carry their drag into the step
    rotor_sq = np.full(4, 4e5)
    wrench = wrench_from_rotors(rotor_sq, P)
    rb = RigidBodyPlant(P, x, drag)
    assert rb.drag is drag
    f = lambda q: plant_derivative(q, wrench, F, M, P, drag, wind, speeds)  # noqa: E731
    np.testing.assert_allclose(
        rb.step(rotor_sq, F, M, 1e-3, wind, speeds), to_flat_state(rk4_step(f, s, 1e-3)), rtol=1e-13
    )
    nom = NominalPlant(P, x, drag)
    force, torque = held_drag(x, F, M, drag, wind, speeds)
    u = wrench_to_pseudo(x, wrench, P)
    d = lumped_disturbance(x, force, torque, P)
    expected = rk4_step(lambda q: nominal_dynamics(q, u, d, P), x, 1e-3)
    np.testing.assert_allclose(nom.step(rotor_sq, F, M, 1e-3, wind, speeds), expected, rtol=1e-13)


def _flight_derivative(plant, rotor_sq, F, M, wind, speeds, h=1e-4):
    """x_dot of eq. (6) of a plant at its state, by a central difference of two RK4 steps of +-h
    from that state (everything held over the steps, as the plants hold it)."""
    x0 = plant.x
    ahead = type(plant)(plant.params, x0, plant.drag).step(rotor_sq, F, M, h, wind, speeds)
    back = type(plant)(plant.params, x0, plant.drag).step(rotor_sq, F, M, -h, wind, speeds)
    return (ahead - back) / (2 * h)


def test_true_lumped_disturbance_is_what_the_plants_accelerate_by():
    """d = (the plant's eq. (6) accelerations) - (eq. (6) of the controller's model with u_applied),
    the plant's taken from its own trajectory: a different vehicle, drag, wind, a force and torque.
    """
    from cadc.models.plants import true_lumped_disturbance

    drag, x, F, M, wind, speeds = _drag_case()
    plant_p = QuadrotorParams(mass=0.6, inertia=(6e-3, 4e-3, 1e-2))
    rotor_sq = np.array([4.1e5, 3.9e5, 4.3e5, 4.0e5])
    u_applied = np.array([5.5, 0.4, -0.3, 0.2])
    nominal = nominal_dynamics(x, u_applied, np.zeros(6), P)
    for rigid, cls in ((True, RigidBodyPlant), (False, NominalPlant)):
        for w, r in ((wind, speeds), (None, None)):
            plant = cls(plant_p, x, drag)
            xdot = _flight_derivative(plant, rotor_sq, F, M, w, r)
            want = np.concatenate([xdot[3:6] - nominal[3:6], xdot[9:12] - nominal[9:12]])
            got = true_lumped_disturbance(
                x, rotor_sq, u_applied, F, M, plant_p, P, rigid, drag, w, r
            )
            assert np.abs(want).max() > 0.5
            np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)
            np.testing.assert_allclose(xdot[0:3], x[3:6], atol=1e-7)  # p' = v: the x used


def test_true_lumped_disturbance_vanishes_for_the_model_itself():
    """Plant = model, the input the rotors give, no force, no drag: d = 0 for both plants (the
    rigid body through Remark 1 is eq. (6)); a force alone gives lumped_disturbance's d."""
    from cadc.models.plants import true_lumped_disturbance

    _, x, F, M, _, _ = _drag_case()
    rotor_sq = np.array([4.1e5, 3.9e5, 4.3e5, 4.0e5])
    u = wrench_to_pseudo(x, wrench_from_rotors(rotor_sq, P), P)
    for rigid in (True, False):
        np.testing.assert_allclose(
            true_lumped_disturbance(x, rotor_sq, u, ZERO3, ZERO3, P, P, rigid), 0.0, atol=1e-11
        )
        np.testing.assert_allclose(
            true_lumped_disturbance(x, rotor_sq, u, F, M, P, P, rigid),
            lumped_disturbance(x, F, M, P),
            rtol=1e-10,
            atol=1e-12,
        )


def test_output_matrix_reads_the_flat_outputs_back():
    """C x of the state the flat map builds from sigma is sigma's values (x, y, z, psi)."""
    from cadc.flat.flatness import flat_to_state_input
    from cadc.models import output_matrix

    sigma = np.random.default_rng(11).normal(0.0, 0.7, (4, 5))
    x, _ = flat_to_state_input(sigma, P)
    C = output_matrix()
    assert C.shape == (4, 12)
    np.testing.assert_array_equal(C @ x, sigma[:, 0])
    np.testing.assert_array_equal(np.abs(C).sum(), 4.0)  # a selection: nothing else enters


def test_plant_work_holds_separate_arrays_of_the_sizes_the_twins_index():
    """The compiled plant step indexes its work arrays without bounds checks: each must have the
    size its docstring gives (12-states, (3,) vectors, the (3, 3) R, (6,) wrenches) and none may
    share memory with another (the twins write several of them in one pass)."""
    from cadc.models.plants import plant_work

    pw = plant_work()
    sizes = {"k2": 12, "k3": 12, "k4": 12, "st": 12, "tmp": 3, "va": 3, "fd": 6, "fm": 6, "sr": 12}
    assert pw._fields == ("k2", "k3", "k4", "st", "tmp", "R", "va", "fd", "fm", "sr")
    for name, n in sizes.items():
        assert getattr(pw, name).shape == (n,), name
    assert pw.R.shape == (3, 3)
    for i, a in enumerate(pw):
        assert a.dtype == np.float64 and a.flags.c_contiguous
        assert not any(np.shares_memory(a, b) for b in pw[i + 1 :])


def test_models_read_the_leading_entries_of_longer_inputs():
    """As the pseudo-control maps: a state with more after it (an observer's [x, d]), longer
    wrenches, inputs and disturbances give the results of their leading 12, 4, 6 and 3 entries."""
    from cadc.models.drag import DragModel, body_drag, rotor_positions
    from cadc.models.sensors import measure

    rng = np.random.default_rng(13)
    x, u, d = rng.normal(size=12) * 0.4, rng.normal(size=4), rng.normal(size=6)
    wrench, F, M = np.array([6.0, 0.01, -0.02, 0.005]), rng.normal(size=3), rng.normal(size=3)
    more = lambda a: np.append(a, 9.0)  # noqa: E731
    np.testing.assert_array_equal(
        nominal_dynamics(more(x), more(u), more(d), P), nominal_dynamics(x, u, d, P)
    )
    s = from_flat_state(x)
    np.testing.assert_array_equal(
        rigid_body_dynamics(more(s), more(wrench), F, M, P), rigid_body_dynamics(s, wrench, F, M, P)
    )
    np.testing.assert_array_equal(from_flat_state(more(x))[:12], s)
    np.testing.assert_array_equal(to_flat_state(more(s))[:12], to_flat_state(s))
    noise, bias = rng.normal(size=12) * 0.01, rng.normal(size=12) * 0.01
    np.testing.assert_array_equal(
        measure(more(x), more(noise), more(bias), False), measure(x, noise, bias, False)
    )
    drag = DragModel(np.full(3, 5e-3), np.full(3, 1e-4), rotor_positions(0.2))
    wind, speeds = rng.normal(size=3), np.full(4, 600.0)
    np.testing.assert_array_equal(
        body_drag(more(s), wind, speeds, drag), body_drag(s, wind, speeds, drag)
    )


def test_plants_built_from_an_integer_state_hold_its_floats():
    x0 = np.array([1, 2, -3, 0, 0, 0, 1, 0, 1, 1, 1, 1])  # a roll and yaw of 1 rad, rates of 1
    rotor_sq = np.full(4, 4e5)
    for cls in (RigidBodyPlant, NominalPlant):
        a, b = cls(P, x0), cls(P, x0.astype(float))
        assert a.x.dtype == np.float64
        np.testing.assert_allclose(a.x, x0, rtol=1e-15, atol=1e-15)
        np.testing.assert_array_equal(
            a.step(rotor_sq, ZERO3, ZERO3, 1e-3), b.step(rotor_sq, ZERO3, ZERO3, 1e-3)
        )
