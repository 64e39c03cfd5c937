"""The bugs :mod:`benchmarks.mutations` plants: each the kind of slip a change to a chain makes.

Every edit is an exact snippet of the current code (found once); a mutation with two edits plants
the same mistake in the chain and in the simulator, so that only a test against independent truth
(the seed's numbers, the integrated dynamics, a calibration run as a user makes it) can see it.
"""

from __future__ import annotations

from .mutations import CLEARANCE_TESTS, TORQUE_TESTS, Edit, Mutation

_MODEL = "stages/torque/model.py"
_STEPS = "stages/torque/phase_steps.py"
_CIRCUIT = "stages/clearance/circuit.py"

TORQUE = [
    Mutation("kj_one_propeller_twice", "k_J with J_B1 for both propellers (eq. 22), in the chain "
             "and the simulator's truth alike", (
                 Edit(_MODEL, "i1 * i1 / j1 + i2 * i2 / j2\n\n\ndef amplitude_ratio",
                      "i1 * i1 / j1 + i2 * i2 / j1\n\n\ndef amplitude_ratio"),)),
    Mutation("stiffness_precedence", "c = 2π·f²/k_J instead of (2π·f)²/k_J (eq. 22), shared with "
             "the simulator", (
                 Edit(_MODEL, "return (2 * math.pi * frequency_hz) ** 2 / k_j",
                      "return 2 * math.pi * frequency_hz ** 2 / k_j"),)),
    Mutation("twist_divides_by_n_minus_1", "δα = (ψ − ψ0)/(n − 1) instead of /n (eq. 16)", (
        Edit(_STEPS, "value = (psi + 2.0 * math.pi * st.wraps - cfg.psi0) / teeth",
             "value = (psi + 2.0 * math.pi * st.wraps - cfg.psi0) / (teeth - 1)"),)),
    Mutation("psi0_added", "δα = (ψ + ψ0)/n: the phase at zero torque added, not subtracted "
             "(eq. 16)", (
                 Edit(_STEPS, "value = (psi + 2.0 * math.pi * st.wraps - cfg.psi0) / teeth",
                      "value = (psi + 2.0 * math.pi * st.wraps + cfg.psi0) / teeth"),)),
    Mutation("speed_over_n_minus_1_teeth", "the speed 2π over n − 1 teeth' duration, not a "
             "revolution's (off by one in the ring)", (
                 Edit(_STEPS, "t_old = rings[st.time_slot].t_gearbox",
                      "t_old = rings[wrap(st.time_slot + 1, teeth + 1)].t_gearbox"),)),
    Mutation("pattern_of_the_next_tooth", "the learnt tooth-pitch pattern of tooth j + 1 removed "
             "from tooth j", (
                 Edit("stages/torque/teeth.py", "return fine - (rings[w_n].pattern",
                      "return fine - (rings[(w_n + 1) % teeth].pattern"),)),
    Mutation("emf_correction_reversed", "the twist's oscillation from the vibration EMF applied "
             "with its sign turned (the fused correction subtracted, not added)", (
                 Edit("stages/torque/twist.py", "d = weight * (a * uk + b * v - r) if ok else 0.0",
                      "d = weight * (r - a * uk - b * v) if ok else 0.0"),)),
    Mutation("emf_fused_regardless", "the vibration EMF fused whether or not it agrees with the "
             "phase route (the coherence weight held at one)", (
                 Edit("stages/torque/twist.py", "weight = min(1.0, max(0.0, (rho - COHERENCE_OFF)",
                      "weight = 1.0 or min(1.0, max(0.0, (rho - COHERENCE_OFF)"),)),
    Mutation("torque_not_masked", "torque M = c·δα written where the reading is flagged invalid", (
        Edit("stages/torque/combine.py", "torque[k] = c[k] * twist[k] if v == 0 else np.nan",
             "torque[k] = c[k] * twist[k]"),)),
    Mutation("tracker_steps_away", "the search tracker's step of eq. 20 with its sign turned", (
        Edit("stages/torque/tracker.py", "nu = min(max(nu + a * delta_rel * nu * move, f_min), f_max)",
             "nu = min(max(nu - a * delta_rel * nu * move, f_min), f_max)"),)),
    Mutation("kalman_slope_never_updated", "the stiffness filter's slope kept at its prediction "
             "(no gain on the trend)", (
                 Edit("stages/torque/kalman.py", "e.xp1 + k1 * (z - e.xp0)", "e.xp1"),)),
    Mutation("smoother_against_the_update", "the fixed-lag smoother's residual taken against the "
             "successor's update, not its prediction (Rauch–Tung–Striebel)", (
                 Edit("stages/torque/kalman.py", "r0, r1 = b.s0 - b.xp0, b.s1 - b.xp1",
                      "r0, r1 = b.s0 - b.x0, b.s1 - b.x1"),)),
]

CLEARANCE = [
    Mutation("inversion_without_1_minus_d", "the circuit's inversion without its factor (1 − d) "
             "(eq. 5/7)", (
                 Edit(_CIRCUIT, "r = c * (1.0 - d) / k", "r = c / k"),)),
    Mutation("circuit_without_1_minus_d_shared", "the factor (1 − d) dropped from the circuit "
             "code and from its inversion: the simulator and the chain agree", (
                 Edit(_CIRCUIT, "/ ((1.0 - d) * (1.0 + a - l))", "/ (1.0 + a - l)"),
                 Edit(_CIRCUIT, "r = c * (1.0 - d) / k", "r = c / k"))),
    Mutation("temperature_not_cancelled", "Δq = −q_I: the gap's q_II not subtracted, so the "
             "sensor's temperature term a stays in", (
                 Edit("stages/clearance/estimate.py", "dq[e] = qgap[e] - qi", "dq[e] = -qi"),)),
    Mutation("gap_sum_not_mean", "q_II as the sum of the gaps on both sides of a passage, not "
             "their mean", (
                 Edit("stages/clearance/estimate.py", "qgap[e] = s / m", "qgap[e] = s"),)),
    Mutation("pchip_segment_off_by_one", "the calibration's cubic evaluated on the next "
             "segment", (
                 Edit("stages/clearance/estimate.py",
                      'j = np.searchsorted(breaks, x, side="right") - 1',
                      'j = np.searchsorted(breaks, x, side="right")'),)),
    Mutation("no_extremum_fit", "the passage's extremum read off its sample, not the fitted "
             "parabola's vertex", (
                 Edit("stages/clearance/fits.py", "return True, c + tv, val, a, left_out",
                      "return True, c + tv, sample, a, left_out"),)),
    Mutation("numbering_off_by_one_blade", "every passage numbered as the next blade", (
        Edit("stages/clearance/numbering_kernel.py", "b = (kk - prm.rotation) % blades",
             "b = (kk - prm.rotation + 1) % blades"),)),
    Mutation("neighbour_share_added", "the neighbours' displacement share added instead of "
             "removed", (
                 Edit("stages/clearance/compensate.py", "v -= mean_dq * sigma[k - 1]",
                      "v += mean_dq * sigma[k - 1]"),)),
    Mutation("response_rows_not_interpolated", "the neighbour response of the nearest lower "
             "calibrated clearance, not interpolated between rows", (
                 Edit("stages/clearance/compensate.py",
                      "out[:] = (1.0 - w) * rows[j] + w * rows[j + 1]", "out[:] = rows[j]"),)),
]

MUTATIONS = [m.with_tests(TORQUE_TESTS) for m in TORQUE] + [m.with_tests(CLEARANCE_TESTS) for m in CLEARANCE]
