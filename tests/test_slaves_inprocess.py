"""The pythonfmu slave classes called directly, without FMI (PythonFMU's "level 1" tests).

Every FMI call is made through the slave's own methods with value references from
``slave.vars``; the checks are that the slaves compute what the model library computes and
that bad input is reported (status error in ``log_queue``, message naming the variable and
the value, doStep returning False) and never raised.
"""
from __future__ import annotations

import math

import pytest
from pythonfmu.enums import Fmi2Status

from controller_fmu.ipbsmc_slave import INTEGRAL_INIT, IPBSMC
from controller_fmu.lqr_slave import LQR
from controller_fmu.pid_slave import PID
from controller_fmu.smc_slave import SMC
from fmu_src.baselines import LQRController, LQRWeights, PIDController, PIDGains, SMCController, SMCGains
from fmu_src.control import IPBSMCController, IPBSMCGains, IPBSMCLaw
from fmu_src.parameters import PlantParameters
from fmu_src.plant import Aero2Plant as PlantModel, initial_state
from plant_fmu.aero2plant_slave import Aero2Plant


def vrs(slave):
    """Value reference by variable name."""
    return {var.name: vr for vr, var in slave.vars.items()}


def errors(slave):
    """Messages the slave logged with status error or worse."""
    return [m.msg for m in slave.log_queue if m.status in (Fmi2Status.error, Fmi2Status.fatal)]


def initialized(cls, name, reals=None, integers=None, booleans=None, strings=None,
                start_time=0.0):
    """A slave instantiated and taken through initialisation, with start values set."""
    slave = cls(instance_name=name)
    vr = vrs(slave)
    if reals:
        slave.set_real([vr[n] for n in reals], list(reals.values()))
    if integers:
        slave.set_integer([vr[n] for n in integers], list(integers.values()))
    if booleans:
        slave.set_boolean([vr[n] for n in booleans], list(booleans.values()))
    if strings:
        slave.set_string([vr[n] for n in strings], list(strings.values()))
    slave.setup_experiment(start_time)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave, vr


OUT = ("theta", "psi", "theta_dot", "psi_dot")


def test_plant_slave_steps_like_the_library():
    """Aero2Plant(instance_name="p") driven through set_real/do_step/get_real gives exactly
    fmu_src.plant.Aero2Plant.step, with the initial state from the theta_0.. parameters."""
    slave, vr = initialized(Aero2Plant, "p", reals={"theta_0": 0.1, "psi_dot_0": -0.2})
    assert slave.get_real([vr[n] for n in OUT]) == [0.1, 0.0, 0.0, -0.2]
    model = PlantModel(PlantParameters())
    state = initial_state(0.1, 0.0, 0.0, -0.2)
    t, h = 0.0, 0.005
    for k in range(20):
        vp, vy = 3.0 + 0.1 * k, -2.0
        slave.set_real([vr["Vp"], vr["Vy"], vr["dVp"]], [vp, vy, 0.25])
        assert slave.do_step(t, h) is True
        state = model.step(state, vp, vy, 0.25, 0.0, h)
        t += h
        assert slave.get_real([vr[n] for n in OUT]) == list(state[:4])
    assert errors(slave) == []


def test_plant_slave_hifi_quantizes_outputs_not_state():
    """With encoder counts the outputs are quantized, the registered true state is not."""
    hifi = {"tau_rotor": 0.165, "Fc_yaw": 0.0029}
    slave, vr = initialized(Aero2Plant, "p", reals={"theta_0": 0.1001, **hifi},
                            integers={"counts_pitch": 2880, "counts_yaw": 4096})
    res = 2 * math.pi / 2880
    theta, theta_true = slave.get_real([vr["theta"], vr["theta_true"]])
    assert theta_true == 0.1001
    assert theta == pytest.approx(round(0.1001 / res) * res, abs=1e-15) and theta != theta_true
    slave.set_real([vr["Vp"]], [10.0])
    assert slave.do_step(0.0, 0.01)
    w_p = slave.get_real([vr["w_p"]])[0]
    assert 0.0 < w_p < 10.0  # the rotor lags the command


def test_controller_slave_evaluates_the_law():
    """IPBSMC slave: outputs of do_step(t, h) are the law at the inputs present at t; the
    integral advances by h*e, as IPBSMCController.step does."""
    gains = IPBSMCGains()
    slave, vr = initialized(IPBSMC, "c")
    ctrl = IPBSMCController(IPBSMCLaw(PlantParameters(), gains))
    e_int = (0.0, 0.0)
    t, h = 0.0, 0.002
    for k in range(5):
        meas = (0.05 * k, -0.1, 0.2, 0.3)
        ref_t, ref_p = (0.1, 0.01, -0.02), (0.5, 0.0, 0.1)
        slave.set_real([vr[n] for n in (*OUT, "theta_ref", "theta_ref_dot", "theta_ref_ddot",
                                        "psi_ref", "psi_ref_dot", "psi_ref_ddot")],
                       [*meas, *ref_t, *ref_p])
        assert slave.do_step(t, h)
        out, e_int = ctrl.step(meas, ref_t, ref_p, e_int, h)
        got = slave.get_real([vr[n] for n in ("Vp", "Vy", "s_theta", "s_psi", "e_theta", "e_psi",
                                              "e_int_theta", "e_int_psi")])
        assert got == [out.Vp, out.Vy, out.s_theta, out.s_psi, out.e_theta, out.e_psi, *e_int]
        t += h
    assert errors(slave) == []


INPUTS = (*OUT, "theta_ref", "theta_ref_dot", "theta_ref_ddot", "psi_ref", "psi_ref_dot",
          "psi_ref_ddot")


def test_controller_slave_integral_init():
    """integral_init (a fixed choice parameter, an Integer: 1 = "surface", the default, 2 =
    "zero"): the integrals start from the inputs present at initialisation as
    IPBSMCController.initial_state has them, s = 0 on the outputs; "zero" starts them at 0;
    another code is refused naming the parameter and the codes, and so is a change after
    initialisation."""
    meas, ref_t, ref_p = (0.1, -0.2, 0.3, 0.0), (0.0, 0.2, 0.0), (0.1, -0.4, 0.0)
    inputs = dict(zip(INPUTS, (*meas, *ref_t, *ref_p)))
    for choice in ("surface", "zero"):
        slave, vr = initialized(IPBSMC, "c", reals=inputs,
                                integers=None if choice == "surface"
                                else {"integral_init": INTEGRAL_INIT.code_of(choice)})
        ctrl = IPBSMCController(IPBSMCLaw(PlantParameters(), IPBSMCGains()), choice)
        e_int = ctrl.initial_state(meas, ref_t, ref_p)
        assert slave.get_real([vr["e_int_theta"], vr["e_int_psi"]]) == list(e_int)
        s = slave.get_real([vr["s_theta"], vr["s_psi"]])
        if choice == "surface":
            assert e_int[0] != 0.0 and s == [pytest.approx(0.0, abs=1e-15)] * 2
        else:
            assert e_int == (0.0, 0.0) and s[0] == pytest.approx((0.3 - 0.2) + 3.0 * 0.1)
        assert errors(slave) == []
        slave.set_integer([vr["integral_init"]], [INTEGRAL_INIT.code_of("zero")])
        assert any("integral_init is a fixed parameter" in m for m in errors(slave)), errors(slave)
    slave = IPBSMC(instance_name="c")
    slave.set_integer([vrs(slave)["integral_init"]], [3])
    assert any("integral_init = 3 rejected" in m and "1 = surface, 2 = zero" in m
               for m in errors(slave)), errors(slave)


@pytest.mark.parametrize("cls, controller, gains, options", [
    (PID, PIDController, PIDGains, {"reference_feedforward": True}),
    (PID, PIDController, PIDGains, {"reference_feedforward": False}),
    (LQR, LQRController, LQRWeights, {"reference_feedforward": False}),
    (SMC, SMCController, SMCGains, {}),
], ids=["PID", "PID_no_ff", "LQR_no_ff", "SMC"])
def test_baseline_slave_steps_like_the_library(cls, controller, gains, options):
    """A baseline slave (reference_feedforward a Boolean parameter of PID and LQR) gives the
    outputs and the state its library controller gives, step by step."""
    slave, vr = initialized(cls, "c", booleans=options or None)
    ctrl = controller(PlantParameters(), gains(**options))
    state = ctrl.initial_state((0.0,) * 4, (0.0,) * 3, (0.0,) * 3)
    t, h = 0.0, 0.002
    for k in range(5):
        meas, ref_t, ref_p = (0.05 * k, -0.1, 0.2, 0.3), (0.1, 0.01, -0.02), (0.5, 0.2, 0.1)
        slave.set_real([vr[n] for n in INPUTS], [*meas, *ref_t, *ref_p])
        assert slave.do_step(t, h)
        out, state = ctrl.step(meas, ref_t, ref_p, state, h)
        got = slave.get_real([vr[n] for n in ("Vp", "Vy", "s_theta", "s_psi", "e_theta", "e_psi",
                                              *cls.STATE)])
        assert got == [out.Vp, out.Vy, out.s_theta, out.s_psi, out.e_theta, out.e_psi, *state]
        t += h
    assert errors(slave) == []


def test_controller_internal_reference():
    """internal_reference = True tracks the sinusoid parameters, ignoring the reference inputs."""
    slave, vr = initialized(IPBSMC, "c", reals={"theta_ref_amplitude": 0.3, "theta_ref_frequency": 0.5,
                                                "theta_ref": 99.0},
                            booleans={"internal_reference": True}, start_time=0.25)
    t = 0.25
    assert slave.do_step(t, 0.002)
    e_theta = slave.get_real([vr["e_theta"]])[0]
    assert e_theta == pytest.approx(-0.3 * math.sin(2 * math.pi * 0.5 * t), rel=1e-15)


def test_nan_input_rejected():
    """A NaN input is refused with a message naming the variable and the value; the value is
    not taken and the next do_step returns False."""
    slave, vr = initialized(Aero2Plant, "p")
    slave.set_real([vr["Vp"]], [math.nan])
    assert slave.Vp == 0.0
    msgs = errors(slave)
    assert any("Vp" in m and "nan" in m for m in msgs), msgs
    assert slave.do_step(0.0, 0.002) is False
    assert any("doStep refused" in m and "Vp" in m for m in errors(slave))


def test_one_call_mixing_good_and_bad_values():
    """set_real takes the inputs of one call directly when all are finite; a call with a bad
    value anywhere (here the last) still stores every good value and rejects only the bad
    one, and a call that also sets a tunable parameter rebuilds the model as on its own."""
    slave, vr = initialized(IPBSMC, "c")
    inputs = ["theta", "psi", "theta_dot", "psi_dot"]
    slave.set_real([vr[n] for n in inputs], [0.1, 0.2, 0.3, 0.4])
    assert [getattr(slave, n) for n in inputs] == [0.1, 0.2, 0.3, 0.4] and not errors(slave)
    slave.set_real([vr[n] for n in inputs], [1.0, 2.0, 3.0, math.inf])
    assert [getattr(slave, n) for n in inputs] == [1.0, 2.0, 3.0, 0.4]
    assert len(errors(slave)) == 1 and "psi_dot = inf rejected" in errors(slave)[0]

    slave, vr = initialized(IPBSMC, "c")
    law_before = slave._controller.law
    slave.set_real([vr["theta"], vr["gamma_theta"]], [0.5, 7.0])
    assert slave.theta == 0.5 and slave.gamma_theta == 7.0
    assert slave._controller.law is not law_before and slave._controller.law.gains.gamma_theta == 7.0
    slave.set_real([vr["theta"], vr["gamma_theta"]], ["x", -1.0])
    assert slave.theta == 0.5 and slave.gamma_theta == 7.0
    assert len(errors(slave)) == 2, errors(slave)


def test_zero_inertia_rejected():
    """Jp = 0 is refused (inertia must be > 0), naming Jp, and the slave will not step."""
    slave = Aero2Plant(instance_name="p")
    vr = vrs(slave)
    slave.set_real([vr["Jp"]], [0.0])
    assert slave.Jp == PlantParameters().Jp
    assert any("Jp" in m and "0.0" in m and "> 0" in m for m in errors(slave)), errors(slave)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert slave.do_step(0.0, 0.002) is False


def test_singular_lambda_in_controller():
    """Kpp*Kyy == Kpy*Kyp in the controller's model: initialisation reports the singular
    Lambda and do_step returns False with that message."""
    singular = {"Kpp": 0.002, "Kyy": 0.003, "Kpy": 0.001, "Kyp": 0.006}
    slave, vr = initialized(IPBSMC, "c", reals=singular)
    assert any("singular" in m for m in errors(slave)), errors(slave)
    assert slave.do_step(0.0, 0.002) is False
    assert any("doStep refused" in m and "singular" in m for m in errors(slave))


def test_unknown_value_reference():
    """An unknown value reference is reported with the valid range; get returns NaN."""
    slave, vr = initialized(Aero2Plant, "p")
    assert slave.get_real([999]) == [pytest.approx(math.nan, nan_ok=True)]
    assert any("unknown value reference 999" in m for m in errors(slave))
    slave.set_real([999], [1.0])
    assert sum("unknown value reference 999" in m for m in errors(slave)) == 2
    # A known reference of another type is named too.
    slave.get_real([vr["counts_pitch"]])
    assert any("counts_pitch" in m and "Integer" in m for m in errors(slave))


def test_negative_and_nonfinite_step_size():
    """do_step with h <= 0 or h = inf returns False with a message giving the step size."""
    for h in (-0.002, 0.0, math.inf):
        slave, vr = initialized(Aero2Plant, "p")
        assert slave.do_step(0.0, h) is False
        assert any("step size" in m and repr(h) in m for m in errors(slave)), errors(slave)


def test_non_contiguous_time_rejected():
    """doStep at a time the FMU is not at is refused."""
    slave, vr = initialized(Aero2Plant, "p")
    assert slave.do_step(0.0, 0.002)
    assert slave.do_step(0.5, 0.002) is False
    assert any("t = 0.5" in m for m in errors(slave))


def test_setting_an_output_is_rejected():
    """set_real on an output is refused with a message, and the output keeps its value."""
    slave, vr = initialized(Aero2Plant, "p", reals={"theta_0": 0.2})
    slave.set_real([vr["theta"]], [1.0])
    assert slave.get_real([vr["theta"]]) == [0.2]
    assert any("theta is an output" in m for m in errors(slave)), errors(slave)


def test_fixed_parameter_after_initialisation_rejected():
    """A fixed parameter cannot change in step mode; a tunable gain can and takes effect."""
    slave, vr = initialized(IPBSMC, "c")
    slave.set_real([vr["Jp"]], [0.5])
    assert slave.Jp == PlantParameters().Jp
    assert any("Jp is a fixed parameter" in m for m in errors(slave))

    fresh, vr = initialized(IPBSMC, "c2", reals={"theta": 0.1})
    assert fresh.do_step(0.0, 0.002)
    v1 = fresh.get_real([vr["Vp"]])[0]
    fresh.set_real([vr["lambda_theta"]], [2 * IPBSMCGains().lambda_theta])
    assert fresh.do_step(0.002, 0.002)
    assert fresh.get_real([vr["Vp"]])[0] != v1
    assert errors(fresh) == []


def test_do_step_before_initialisation():
    """do_step before exitInitializationMode is refused, not raised."""
    slave = Aero2Plant(instance_name="p")
    assert slave.do_step(0.0, 0.002) is False
    assert any("before exitInitializationMode" in m for m in errors(slave))


def test_exception_in_model_is_reported_not_raised(monkeypatch):
    """An exception inside the model during do_step becomes a logged error and False."""
    slave, vr = initialized(Aero2Plant, "p")

    def broken(*_args, **_kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(slave._unit, "step", broken)
    assert slave.do_step(0.0, 0.002) is False
    assert any("RuntimeError: boom" in m for m in errors(slave)), errors(slave)


def test_ctrl_c_inside_any_fmi_call_is_an_fmi_error(monkeypatch):
    """A KeyboardInterrupt raised inside an FMI call (Ctrl-C lands in the FMU's Python code)
    never leaves the call: the three step-loop calls, which guard themselves, and a call
    guarded by the wrapper answer as FMI errors, log the interruption and call the
    ``interrupted`` hook."""
    def ctrl_c(*_args, **_kwargs):
        raise KeyboardInterrupt

    calls = {
        "do_step": (lambda s, vr: s.do_step(0.0, 0.002), "advance", False),
        "get_real": (lambda s, vr: s.get_real([vr["theta"], vr["psi"]]), "_get", "nan"),
        "set_real": (lambda s, vr: s.set_real([vr["Vp"]], [1.0]), "_set", None),
        "terminate": (lambda s, vr: s.terminate(), "shutdown", None),
    }
    for call, (make_call, inner, answer) in calls.items():
        slave, vr = initialized(Aero2Plant, "p")
        hooked = []
        monkeypatch.setattr(slave, "interrupted", lambda hooked=hooked: hooked.append(True))
        monkeypatch.setattr(slave, inner, ctrl_c)
        if call == "set_real":  # make the direct path fall through to the checked one
            monkeypatch.setattr(slave, "_plain_real_inputs", {})
        result = make_call(slave, vr)
        if answer == "nan":
            assert len(result) == 2 and all(math.isnan(v) for v in result), call
        else:
            assert result == answer, call
        assert hooked == [True], call
        assert any(f"{call}: interrupted (Ctrl-C)" in m for m in errors(slave)), (call, errors(slave))


def test_fmu_state_roundtrip_inprocess():
    """_get_fmu_state / _set_fmu_state (what get/set/serialize FMU state use) restore the
    plant's integrator state and time, and the controller's integral, exactly."""
    plant, pvr = initialized(Aero2Plant, "p", reals={"tau_rotor": 0.165})
    ctrl, cvr = initialized(IPBSMC, "c")

    def step(t):
        ctrl.set_real([cvr[n] for n in OUT], plant.get_real([pvr[n] for n in OUT]))
        ctrl.set_real([cvr["theta_ref"]], [0.2])
        assert ctrl.do_step(t, 0.002)
        plant.set_real([pvr["Vp"], pvr["Vy"]], ctrl.get_real([cvr["Vp"], cvr["Vy"]]))
        assert plant.do_step(t, 0.002)
        return plant.get_real([pvr[n] for n in (*OUT, "w_p")]) + ctrl.get_real([cvr["e_int_theta"]])

    for k in range(10):
        step(k * 0.002)
    saved = (plant._fmu_state_to_bytes(plant._get_fmu_state()),
             ctrl._fmu_state_to_bytes(ctrl._get_fmu_state()))
    first = [step(k * 0.002) for k in range(10, 20)]
    plant._set_fmu_state(plant._fmu_state_from_bytes(saved[0]))
    ctrl._set_fmu_state(ctrl._fmu_state_from_bytes(saved[1]))
    again = [step(k * 0.002) for k in range(10, 20)]
    assert again == first
    assert errors(plant) == [] and errors(ctrl) == []


def test_plant_outputs_in_initialization_mode():
    """get_real in initialisation mode answers the initial state from theta_0.. (quantized),
    so an importer can pass it on before exitInitializationMode."""
    slave = Aero2Plant(instance_name="p")
    vr = vrs(slave)
    slave.set_real([vr["theta_0"], vr["psi_dot_0"]], [0.2, -0.1])
    slave.set_integer([vr["counts_pitch"]], [2880])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    res = 2 * math.pi / 2880
    assert slave.get_real([vr[n] for n in OUT]) == [round(0.2 / res) * res, 0.0, 0.0, -0.1]
    slave.exit_initialization_mode()
    assert slave.get_real([vr["theta"]]) == [round(0.2 / res) * res]
    assert errors(slave) == []


@pytest.mark.parametrize("foreign", [
    {"a": 1},
    "not a dict",
    "the controller's",
    "theta as text",
])
def test_a_state_that_is_not_this_fmus_is_refused_and_the_instance_stays_usable(foreign):
    """A deserialized state of another FMU, of another layout or with wrong types is
    refused with an error, before anything changes; the instance keeps stepping."""
    plant, _ = initialized(Aero2Plant, "p", reals={"theta_dot_0": 0.5})
    plant.do_step(0.0, 0.002)
    own = plant._get_fmu_state()
    if foreign == "the controller's":
        foreign = initialized(IPBSMC, "c")[0]._get_fmu_state()
    elif foreign == "theta as text":
        foreign = {**own, "theta": "x"}
    before = plant._get_fmu_state()
    plant._set_fmu_state(foreign)
    assert any("setFMUstate refused" in m for m in errors(plant))
    assert plant._get_fmu_state() == before
    assert plant.do_step(0.002, 0.002)  # still usable: no fault recorded
    plant._set_fmu_state(own)  # its own state is still taken
    assert plant._get_fmu_state()["theta_true"] == own["theta_true"]
