"""The mutants: one physically meaningful change each, and the tests that should kill it.

``file`` is relative to ``src/``. ``original`` must occur exactly once in its file
(the harness refuses to run otherwise). ``tests`` are pytest node ids or files,
relative to the repository root; pytest stops at the first failure (it runs the
tests of one file in file order, whatever order they are named in: to see whether
one particular test kills a mutant, use ``run.py NAME --tests NODE``).
``equivalent`` is the argument for a mutant that no test can kill because it does
not change the physics of anything shipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Edit:
    file: str
    original: str
    replacement: str


@dataclass(frozen=True)
class Mutant:
    name: str
    edits: tuple[Edit, ...]
    change: str
    why: str
    tests: tuple[str, ...]
    equivalent: str = field(default="")


def _m(name, edits, change, why, tests, equivalent=""):
    if isinstance(edits, Edit):
        edits = (edits,)
    return Mutant(name, tuple(edits), change, why, tuple(tests), equivalent)


T = "tests/"
WORLD = (T + "test_transparency.py", T + "test_engine.py", T + "test_bilateral.py")
# transparency judged on the true forces f_op, f_env (issue 15, item 2)
FELT = (T + "test_transparency.py::test_operator_feels_only_the_nominal_inertia_in_free_motion",
        T + "test_transparency.py::test_operator_feels_the_wall_in_contact")

MUTANTS: tuple[Mutant, ...] = (
    # -- the sixteen of the first run (issue 15) ---------------------------------------------
    _m("dob-sign",
       Edit("bilateral/observers/dob.py",
            "nominal_force_constant * current_prev - nominal_mass * (velocity - velocity_prev)",
            "nominal_force_constant * current_prev + nominal_mass * (velocity - velocity_prev)"),
       "DOB: `K_n i - M_n sV` → `K_n i + M_n sV`",
       "the inertial term of eq 13 with the wrong sign",
       (T + "test_observers.py", T + "test_bilateral.py")),
    _m("saturation-not-fed-back",
       (Edit("bilateral/devices.py", '"d_dob", "fo_v", "fo_d")\n',
             '"d_dob", "fo_v", "fo_d", "i_raw")\n'),
        Edit("bilateral/devices.py", " S_FO_D_Y2, S_D_DOB, S_FO_V, S_FO_D) = STATE.offsets\n",
             " S_FO_D_Y2, S_D_DOB, S_FO_V, S_FO_D, S_I_RAW) = STATE.offsets\n"),
        Edit("bilateral/devices.py",
             "    i_prev = S[s0 + S_I_PREV, b]\n    v_pd = ",
             "    i_prev = S[s0 + S_I_RAW, b]\n    v_pd = "),
        Edit("bilateral/devices.py",
             "    S[s0 + S_I_PREV, b] = current\n",
             "    S[s0 + S_I_PREV, b] = current\n"
             "    S[s0 + S_I_RAW, b] = (P[p0 + P_MN, b] * acceleration_ref + S[s0 + S_D_HAT, b])"
             " / P[p0 + P_KN, b]\n")),
       "DOB and RFOB fed the unsaturated current while the motor gets the saturated one",
       "the observers attribute the clipped current to a disturbance and wind up",
       WORLD),
    _m("rfob-friction",
       Edit("bilateral/devices.py", "known + P[p0 + P_KNOWN_GRAVITY, b])", "P[p0 + P_KNOWN_GRAVITY, b])"),
       "RFOB without the known-friction term",
       "eq 15 removes B v + F_c sgn v; without it friction is reflected to the operator",
       (*FELT, T + "test_transparency.py", T + "test_bilateral.py")),
    _m("filter-pole",
       Edit("bilateral/filters.py", "return math.exp(-cutoff_rad_s * period_s)",
            "return math.exp(-0.5 * cutoff_rad_s * period_s)"),
       "low-pass pole `exp(-gT)` → `exp(-gT/2)`",
       "every DOB/RFOB cut-off halved",
       (T + "test_filters.py", T + "test_observers.py")),
    _m("eq75-term",
       Edit("bilateral/controllers/smc.py",
            "step = ((sigma - S[s0 + S_SIGMA, b]) / period + P[p0 + P_LAMBDA, b] * sigma",
            "step = (P[p0 + P_LAMBDA, b] * sigma"),
       "SMC recursion without `(σ[k] - σ[k-1])/T`",
       "the printed eq 75 (E17): u integrates σ, the error loop is unstable",
       (T + "test_smc.py",)),
    _m("virtual-plant-t2",
       Edit("bilateral/controllers/smc.py", " + 0.5 * period * period * a_prev", ""),
       "virtual plant `x_v += T v_v + T²/2 a` without the T²/2 term",
       "the virtual slave is not the exact ZOH nominal plant",
       (T + "test_smc.py",)),
    _m("eq83-sign",
       Edit("bilateral/controllers/force_delay.py",
            "k_new = k_hat + period * g_eff * x_e * (f_s_pair - k_hat * x_e)",
            "k_new = k_hat - period * g_eff * x_e * (f_s_pair - k_hat * x_e)"),
       "stiffness adaptation with the printed sign of eq 83",
       "E19: K̃' = +γ x_e² K̃ diverges",
       (T + "test_force_delay.py",)),
    _m("early-channel",
       # both the schedule's arrival ticks and the simulator's compiled delivery plan
       (Edit("bilateral/network/delay.py", "np.maximum(lag, 0)", "np.maximum(lag - 1, 0)"),
        Edit("bilateral/network/channel.py", "ticks = int(lag) if lag > 0.0 else 0",
             "ticks = int(lag) - 1 if lag > 1.0 else 0")),
       "every packet used one sample before it arrives",
       "the delay channel delivers from the future",
       (T + "test_delay.py", T + "test_network.py")),
    _m("ndob-cutoff-half",
       Edit("bilateral/controllers/network_position.py",
            "lowpass_pole(params.network_observer_cutoff_rad_s, period_s)",
            "lowpass_pole(0.5 * params.network_observer_cutoff_rad_s, period_s)"),
       "network-DOB cut-off halved",
       "below the 200.6 rad/s the stability analysis requires",
       (T + "test_network.py", T + "test_stability.py")),
    _m("ndob-cutoff-double",
       Edit("bilateral/controllers/network_position.py",
            "lowpass_pole(params.network_observer_cutoff_rad_s, period_s)",
            "lowpass_pole(2.0 * params.network_observer_cutoff_rad_s, period_s)"),
       "network-DOB cut-off doubled",
       "the loop built is not the loop analysed",
       (T + "test_network.py", T + "test_stability.py")),
    _m("ndob-wrong-source",
       Edit("bilateral/controllers/network_position.py",
            "lowpass_pole(params.network_observer_cutoff_rad_s, period_s)",
            "lowpass_pole(est.dob_cutoff_rad_s, period_s)"),
       "network-DOB pole from the slave DOB's cut-off",
       "a parameter that is not used end to end",
       (T + "test_network.py", T + "test_stability.py")),
    _m("eq63-kd",
       Edit("bilateral/controllers/network_position.py",
            "u = i_c - P[p0 + P_KP, b] * x_hat - P[p0 + P_KD, b] * v_hat",
            "u = i_c - P[p0 + P_KP, b] * x_hat"),
       "estimator model current without `-K_D v̂` (eq 63)",
       "the network DOB's model no longer is the slave's closed loop",
       (T + "test_network.py",)),
    _m("mac-skipped",
       Edit("bilateral/realtime/packets.py", "if not hmac.compare_digest(",
            "if False and not hmac.compare_digest("),
       "received packets' MAC not verified",
       "forged or altered packets are accepted",
       (T + "test_rt_packets.py", T + "test_rt_link.py")),
    _m("mac-header-only",
       Edit("bilateral/realtime/packets.py", "h.update(body)", "h.update(bytes(body)[:HEADER.size])"),
       "MAC over the header only",
       "the payload (forces, positions) can be altered undetected",
       (T + "test_rt_packets.py", T + "test_rt_link.py")),
    _m("alpha-beta-swapped",
       Edit("bilateral/controllers/bilateral.py", "return (beta * a_dif + alpha * a_com) / total",
            "return (alpha * a_dif + beta * a_com) / total"),
       "eq 22 with α and β swapped",
       "with α ≠ β the modes no longer decouple",
       (T + "test_bilateral.py",)),
    _m("rfob-cutoff-source",
       Edit("bilateral/devices.py", "p[P_RFOB_POLE] = lowpass_pole(est.rfob_cutoff_rad_s, period_s)",
            "p[P_RFOB_POLE] = lowpass_pole(est.dob_cutoff_rad_s, period_s)"),
       "RFOB pole from the DOB cut-off",
       "`rfob_cutoff_rad_s` (100 rad/s in three presets) silently ignored",
       (T + "test_transparency.py", T + "test_force_scenarios.py", T + "test_force_delay.py")),
    _m("stiffness-pair-from-xhat",
       Edit("bilateral/worlds/network.py",
            "stiffness_update(p, ADAPT_P.start, s, ADAPT_S.start, i, s[X_D, i], s[F_D, i], "
            "s[MEAS_NEW, i] > 0.5)",
            "stiffness_update(p, ADAPT_P.start, s, ADAPT_S.start, i, s[CTRL_S.x_hat, i], "
            "s[F_D, i], s[MEAS_NEW, i] > 0.5)"),
       "K̂ adapted from (x̂_s, F_s(t - D_m)) instead of the delayed pair",
       "E21: position and force of different instants bias K̂",
       (T + "test_force_delay.py", T + "test_force_scenarios.py")),
    # -- ten more ---------------------------------------------------------------------------
    _m("hand-mass-sign",
       Edit("bilateral/sim/_shared.py", "return x, v, f_spring - p[oper_p0 + O_MASS, b] * acc",
            "return x, v, f_spring + p[oper_p0 + O_MASS, b] * acc"),
       "true hand force `f_op` with the hand's inertia of the wrong sign",
       "the recorded true operator force is wrong whenever the hand accelerates",
       (T + "test_transparency.py",
        T + "test_network.py::test_hand_mode_master_is_unpowered_and_moved_by_the_hand",
        T + "test_bilateral.py")),
    _m("force-gain-ignored",
       Edit("bilateral/controllers/bilateral.py", "-self.force_gain / nominal_mass_kg",
            "-1.0 / nominal_mass_kg"),
       "K3 = -1/M_n whatever K_f",
       "the force gain K_f is not used (K_f = 1 in every preset hides it)",
       (T + "test_bilateral.py",)),
    _m("viscous-known-sign",
       Edit("bilateral/observers/rfob.py", "return viscous * velocity + coulomb",
            "return -viscous * velocity + coulomb"),
       "known viscous friction added instead of removed",
       "the RFOB reflects twice the viscous friction",
       (*FELT, T + "test_transparency.py", T + "test_observers.py")),
    _m("tustin-gain",
       Edit("bilateral/filters.py", "2.0 * cutoff_rad_s / (2.0 + gT)",
            "2.0 * cutoff_rad_s / (2.0 + 2.0 * gT)"),
       "pseudo-derivative (Tustin) gain `2g/(2+gT)` → `2g/(2+2gT)`",
       "velocity estimate off by ~10 % at DC",
       (T + "test_filters.py", T + "test_bilateral.py")),
    _m("encoder-truncates",
       Edit("bilateral/plants/motor.py", "math.floor(position / resolution + 0.5)",
            "math.floor(position / resolution)"),
       "encoder truncates instead of rounding",
       "half a count of bias on every position",
       (T + "test_plants.py",)),
    _m("stiction-at-coulomb",
       Edit("bilateral/plants/motor.py", "stuck = slow & (abs(drive) <= static)",
            "stuck = slow & (abs(drive) <= coulomb)"),
       "break-away at the Coulomb instead of the static level",
       "stiction (0.5 N in the thesis) disappears",
       (T + "test_plants.py",)),
    _m("dob-compensation-sign",
       Edit("bilateral/observers/dob.py",
            "(nominal_mass * acceleration_ref + d_hat) / nominal_force_constant",
            "(nominal_mass * acceleration_ref - d_hat) / nominal_force_constant"),
       "acceleration control adds −τ̂ instead of +τ̂",
       "the DOB doubles the disturbance instead of cancelling it",
       (T + "test_observers.py", T + "test_bilateral.py")),
    _m("wall-damper-pulls",
       Edit("bilateral/plants/environment.py", "return force if (penetration > 0.0) & (force > 0.0) else 0.0",
            "return force if penetration > 0.0 else 0.0"),
       "the wall's damper may pull the slave back",
       "a wall only pushes",
       (T + "test_plants.py", T + "test_contact.py")),
    _m("grasp-k6-sign",
       Edit("bilateral/controllers/grasping.py", "- P[p0 + P_K6, b] * (x_m - x_s))",
            "+ P[p0 + P_K6, b] * (x_m - x_s))"),
       "eq 38: `-K6 (x_m - x_s)` → `+K6 (x_m - x_s)`",
       "the grasp position term with the wrong sign",
       (T + "test_grasping.py",)),
    _m("ndob-trapezoid",
       Edit("bilateral/observers/network_dob.py", "dx = dx_prev + 0.5 * period_s * (dv + dv_prev)",
            "dx = dx_prev + period_s * dv_prev"),
       "network-DOB position correction by the rectangle instead of the trapezoid rule",
       "x̂ lags by half a sample of the velocity correction",
       (T + "test_network.py", T + "test_delay.py")),
)
