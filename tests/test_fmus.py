"""Built plant and deflection FMUs under fmpy: compliance, equality with the core, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from orchestration.cosim.fmi import FmuCallError, FmuInstance
from orchestration.interop.fmus import ensure_built
from turbineshell.core import (
    DeflectionModel,
    PlantConditions,
    ShellParameters,
    ThermalModel,
    preset,
)
from turbineshell.fmu.build import validate

#: Every test here builds and loads the FMUs.
pytestmark = pytest.mark.slow

HEATER_W = ShellParameters().heater_power_W  # rated power of the default preset [W]

ZONES = range(1, 21)
NODES = range(12)
DISCARD = 2


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.mark.parametrize("name", ["plant", "deflection", "controller"])
def test_fmu_passes_fmpy_and_fmutool_validation(fmus, name):
    """fmpy.validation.validate_fmu and fmutool -check report no problem."""
    assert validate(fmus[name]) == []


def test_units_are_declared_in_si_with_display_units(fmus):
    """Every Real has an SI unit (or is declared dimensionless) and K/m show as degC/mm."""
    with FmuInstance(fmus["plant"], "units") as plant:
        v = plant.variables
        assert (v["T_zone_7"].unit, v["T_zone_7"].displayUnit) == ("K", "degC")
        assert v["P_heater_7"].unit == "W"
        assert v["E_heater"].unit == "J"
        assert v["blanket_contact_conductance_W_per_K"].unit == "W/K"
        assert v["initial_lower_excess_K"].displayUnit is None  # a difference: no offset
        for var in plant.md.modelVariables:
            if var.type == "Real" and var.unit is None:
                assert var.description.endswith("[-]"), var.name
    with FmuInstance(fmus["deflection"], "units") as defl:
        assert (defl.variables["y_mid"].unit, defl.variables["y_mid"].displayUnit) == ("m", "mm")


def _switching_pattern(k: int) -> np.ndarray:
    return np.array([(k // (3 + z % 4) + z) % 3 == 0 for z in ZONES])


def test_plant_fmu_reproduces_core_with_faults(fmus):
    """50 h with heaters switching and faults as FMU parameters equals ThermalModel."""
    p, profile = preset()
    cond = (PlantConditions(loss_lower_factor=1.5, rotor_htc_factor=0.8)
            .with_zone("heater_failed", 3, True)
            .with_zone("heater_stuck_on", 12, True)
            .with_zone("contact_resistance_factor", 5, 20.0)
            .with_zone("ambient_loss_factor", 7, 1.2))
    params = {"heater_failed_3": True, "heater_stuck_on_12": True,
              "contact_resistance_factor_5": 20.0, "ambient_loss_factor_7": 1.2,
              "loss_lower_factor": 1.5, "rotor_htc_factor": 0.8}
    model = ThermalModel(p, cond)
    x = model.initial_state(profile)
    lay = model.layout
    with FmuInstance(fmus["plant"], "plant") as plant:
        plant.initialize(parameters=params)
        cmd = plant.port([f"heater_cmd_{z}" for z in ZONES], "Boolean")
        nodes = plant.port([f"T_upper_{j}" for j in NODES] + [f"T_lower_{j}" for j in NODES])
        power = plant.port([f"P_heater_{z}" for z in ZONES])
        for k in range(50 * 60):
            pattern = _switching_pattern(k)
            cmd.push(pattern)
            plant.do_step(60.0 * k, 60.0)
            x = model.step(x, model.effective_heaters(pattern), 60.0)
        np.testing.assert_allclose(nodes.pull(), x[lay.shell, 0], rtol=0, atol=1e-9)
        expected_power = model.effective_heaters(_switching_pattern(50 * 60 - 1))[:, 0] * HEATER_W
        np.testing.assert_array_equal(power.pull(), expected_power)
        assert power.values[2] == 0.0 and power.values[11] == HEATER_W  # failed 3, stuck 12


def test_plant_fmu_energy_outputs_balance(fmus):
    """Through the FMU outputs: heater energy = change of stored energy + losses (1e-9)."""
    with FmuInstance(fmus["plant"], "plant") as plant:
        plant.initialize()
        cmd = plant.port([f"heater_cmd_{z}" for z in ZONES], "Boolean")
        power = plant.port([f"P_heater_{z}" for z in ZONES])
        energy = plant.port(["E_heater", "E_loss", "E_stored"])
        stored0 = energy.pull()[2]
        delivered = 0.0
        for k in range(24 * 60):
            cmd.push(_switching_pattern(k))
            plant.do_step(60.0 * k, 60.0)
            delivered += power.pull().sum() * 60.0
        e_heater, e_loss, stored = energy.pull()
    assert e_heater == pytest.approx(delivered, rel=1e-12)
    assert abs(e_heater - (stored - stored0) - e_loss) <= 1e-9 * e_heater


def test_fault_parameter_changed_mid_run_takes_effect(fmus):
    """A tunable fault parameter set during the run (stuck relay at 2 h) acts from then on."""
    with FmuInstance(fmus["plant"], "plant") as plant:
        plant.initialize()
        power = plant.port(["P_heater_7"])
        for k in range(240):
            if k == 120:
                plant.set_values({"heater_stuck_on_7": True, "loss_lower_factor": 6.0})
            plant.do_step(60.0 * k, 60.0)
            assert power.pull()[0] == (HEATER_W if k >= 120 else 0.0)


def test_deflection_fmu_reproduces_core(fmus):
    """Random node temperatures: FMU outputs equal DeflectionModel, with and without ends."""
    p, _ = preset()
    model = DeflectionModel(p)
    rng = np.random.default_rng(7)
    names = [f"T_upper_{j}" for j in NODES] + [f"T_lower_{j}" for j in NODES]
    for estimate_ends in (True, False):
        with FmuInstance(fmus["deflection"], "defl") as defl:
            defl.initialize(parameters={"estimate_end_nodes": estimate_ends})
            inputs = defl.port(names)
            outputs = defl.port([f"y_station_{j}" for j in range(1, 11)] + ["y_mid"])
            dts = defl.port([f"dT_element_{e}" for e in range(1, 6)])
            for k in range(5):
                temps = 600.0 + 30.0 * rng.standard_normal(24)
                inputs.push(temps)
                defl.do_step(60.0 * k, 60.0)
                up, lo = temps[:12], temps[12:]
                if estimate_ends:
                    up, lo = model.nodes_from_zones(np.concatenate([up[1:-1], lo[1:-1]]), 10)
                np.testing.assert_allclose(outputs.pull(), model.deflection(up, lo),
                                           rtol=1e-12, atol=1e-15)
                np.testing.assert_allclose(dts.pull(), model.element_differentials(up, lo),
                                           rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("value, fragment", [
    (float("nan"), "= nan is invalid: allowed range [200, 1500]"),
    (5000.0, "= 5000 is invalid: allowed range [200, 1500]"),
    (-3.0, "= -3 is invalid: allowed range [200, 1500]"),
])
def test_deflection_fmu_rejects_bad_temperature_with_discard(fmus, value, fragment):
    """A NaN or out-of-range temperature gives fmi2Discard and a logged message naming it."""
    with FmuInstance(fmus["deflection"], "defl") as defl:
        defl.initialize()
        temp = defl.port(["T_upper_3"])
        defl.do_step(0.0, 60.0)
        temp.push([value])
        with pytest.raises(FmuCallError) as err:
            defl.do_step(60.0, 60.0)
        assert err.value.status == DISCARD
        assert "T_upper_3" in str(err.value) and fragment in str(err.value)
        temp.push([650.0])  # corrected input: the instance works again
        defl.do_step(60.0, 60.0)


@pytest.mark.parametrize("parameters, message", [
    ({"contact_resistance_factor_7": 0.0},
     "contact_resistance_factor_7' = 0 is invalid: allowed range [0.001, 10000]"),
    ({"heater_power_W": -5.0}, "heater_power_W' = -5 is invalid: allowed range [0, 10000000]"),
    ({"initial_peak_K": float("nan")},
     "initial_peak_K' = nan is invalid: allowed range [200, 1200]"),
])
def test_plant_fmu_rejects_bad_parameters_without_crashing(fmus, parameters, message):
    """A bad parameter is logged at initialisation (naming field, value, range) and every
    step is then discarded; the instance can still be terminated and freed."""
    with FmuInstance(fmus["plant"], "plant") as plant:
        with pytest.raises(FmuCallError) as err:
            plant.initialize(parameters=parameters)
        assert message in str(err.value)
        with pytest.raises(FmuCallError) as err:
            plant.do_step(0.0, 60.0)
        assert err.value.status == DISCARD


def test_plant_fmu_rejects_bad_tunable_parameter_mid_run(fmus):
    """An infinite loss factor set during the run: fmi2Discard naming the value."""
    with FmuInstance(fmus["plant"], "plant") as plant:
        plant.initialize()
        plant.do_step(0.0, 60.0)
        plant.set_values({"loss_lower_factor": float("inf")})
        with pytest.raises(FmuCallError) as err:
            plant.do_step(60.0, 60.0)
        assert err.value.status == DISCARD
        assert "loss_lower_factor' = inf is invalid" in str(err.value)


def test_all_fmus_work_together_in_a_fresh_process(fmus, tmp_path):
    """All three FMUs (two deflection instances) in one new interpreter that never imported
    the project: every FMU runs on its bundled copy of the core, and they share it."""
    script = textwrap.dedent(f"""
        import json, os, sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        def load(path, name, **params):
            md = read_model_description(path)
            vr = {{v.name: v.valueReference for v in md.modelVariables}}
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), instanceName=name,
                            modelIdentifier=md.coSimulation.modelIdentifier)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            for key, value in params.items():
                setter = fmu.setBoolean if isinstance(value, bool) else fmu.setReal
                setter([vr[key]], [value])
            fmu.exitInitializationMode()
            return fmu, vr

        plant, pv = load({str(fmus['plant'])!r}, 'plant')
        est, ev = load({str(fmus['deflection'])!r}, 'estimator')
        truth, tv = load({str(fmus['deflection'])!r}, 'truth', estimate_end_nodes=False)
        # a 500 degC hold, above the shell's start: the relays close from the first sample
        ctrl, cv = load({str(fmus['controller'])!r}, 'controller', hold_min_K=773.15)
        names = [f'T_upper_{{j}}' for j in range(12)] + [f'T_lower_{{j}}' for j in range(12)]
        zones = [f'T_zone_{{z}}' for z in range(1, 21)]
        closed = 0
        for k in range(30):
            plant.doStep(60.0 * k, 60.0)
            nodes = plant.getReal([pv[n] for n in names])
            truth.setReal([tv[n] for n in names], nodes)
            est.setReal([ev[n] for n in names[1:11] + names[13:23]],
                        plant.getReal([pv[z] for z in zones]))
            truth.doStep(60.0 * k, 60.0)
            est.doStep(60.0 * k, 60.0)
            ctrl.setReal([cv[z] for z in zones], plant.getReal([pv[z] for z in zones]))
            ctrl.setReal([cv[f'y_est_{{j}}'] for j in range(1, 11)],
                         est.getReal([ev[f'y_station_{{j}}'] for j in range(1, 11)]))
            ctrl.doStep(60.0 * k, 60.0)
            cmd = ctrl.getBoolean([cv[f'heater_cmd_{{z}}'] for z in range(1, 21)])
            plant.setBoolean([pv[f'heater_cmd_{{z}}'] for z in range(1, 21)], cmd)
            closed += sum(cmd)
        result = {{'nodes': nodes, 'y_truth': truth.getReal([tv['y_mid']])[0],
                  'y_est': est.getReal([ev['y_mid']])[0],
                  'core': sys.modules['turbineshell'].__file__,
                  'relays_closed': closed}}
        for fmu in (plant, est, truth, ctrl):
            fmu.terminate()
            fmu.freeInstance()
        print(json.dumps(result), flush=True)
        # pythonfmu 0.7.0 FMUs in a fresh Python host can corrupt the heap at interpreter
        # exit, after every result (docs/fmus.md, Known limitations): end without the exit
        # handlers, as hosts/c does; everything above has run and been checked
        os._exit(0)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert "resources" in result["core"], result["core"]  # the bundled copy, not src/
    p, _ = preset()
    nodes = np.array(result["nodes"])
    expected = DeflectionModel(p).deflection(nodes[:12], nodes[12:])[-1]
    assert result["y_truth"] == pytest.approx(expected, rel=1e-12)
    assert np.isfinite(result["y_est"]) and result["y_est"] != result["y_truth"]
    assert result["relays_closed"] > 0  # the controller acted on its hold references


def test_readme_interface_tables_are_current(fmus):
    """The interface tables in fmus/*/README.md and docs/fmus.md match the built model
    descriptions (regenerate with python -m orchestration.interop.interface_tables)."""
    from orchestration.interop import interface_tables

    assert interface_tables.main(["--check"]) == 0


def test_fmus_bundle_only_the_core_and_the_glue(fmus):
    """Each FMU carries the physics core and the FMU glue (with the declaration of the
    variables and the model descriptions built from it), not the campaign kernel, its
    generated products, the closed loop's wiring or the build tool, so changing those
    stales no FMU."""
    import zipfile

    from orchestration.interop.fmus import BUNDLE, PACKAGE_DIR, is_current

    expected = set()
    for part in BUNDLE:
        path = PACKAGE_DIR / part
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        expected |= {f"resources/turbineshell/{f.relative_to(PACKAGE_DIR).as_posix()}"
                     for f in files}
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            bundled = {n for n in z.namelist() if n.startswith("resources/turbineshell/")}
        assert bundled == expected, name
        assert {"resources/turbineshell/fmu/interface.py",
                "resources/turbineshell/fmu/descriptions.py"} <= bundled, name
        assert not any(n.endswith(("_products.py", "fmu/build.py", "fmu/wiring.py", ".c"))
                       or "/batch/" in n for n in bundled)
        assert is_current(name)
