"""Fault specifications: grammar, registry, error messages, and the onset step of the master."""

from __future__ import annotations

import pytest

from turbineshell.faults import (
    AIRGAP_DEFAULT,
    FAULT_KINDS,
    Fault,
    FaultSpecError,
    InputOverride,
    ParameterOverride,
    SensorOverride,
    grammar_help,
    onset_step,
    parse_fault,
    parse_faults,
)

PO, IO, SO = ParameterOverride, InputOverride, SensorOverride

# spec -> (kind, zones, factor, overrides)
VALID = {
    "failed:7": ("failed", (7,), None, [PO("heater_failed", 7, True, 0.0)]),
    "stuck_on:7": ("stuck_on", (7,), None, [IO(7, True, 0.0)]),
    "stuck_off:3": ("stuck_off", (3,), None, [IO(3, False, 0.0)]),
    "airgap:3": ("airgap", (3,), 20.0, [PO("contact_resistance_factor", 3, 20.0, 0.0)]),
    "airgap:3:5.5": ("airgap", (3,), 5.5, [PO("contact_resistance_factor", 3, 5.5, 0.0)]),
    "loss_lower:6": ("loss_lower", (), 6.0, [PO("loss_lower_factor", None, 6.0, 0.0)]),
    "loss_upper:2": ("loss_upper", (), 2.0, [PO("loss_upper_factor", None, 2.0, 0.0)]),
    "failed:15,16": ("failed", (15, 16), None,
                     [PO("heater_failed", 15, True, 0.0), PO("heater_failed", 16, True, 0.0)]),
    "stuck_on:1,20": ("stuck_on", (1, 20), None,
                      [IO(1, True, 0.0), IO(20, True, 0.0)]),
    "airgap:4,5:2": ("airgap", (4, 5), 2.0, [PO("contact_resistance_factor", 4, 2.0, 0.0),
                                             PO("contact_resistance_factor", 5, 2.0, 0.0)]),
    "stuck_on:7@50h": ("stuck_on", (7,), None, [IO(7, True, 180000.0)]),
    "failed:15,16@2h": ("failed", (15, 16), None, [PO("heater_failed", 15, True, 7200.0),
                                                   PO("heater_failed", 16, True, 7200.0)]),
    "airgap:3:20@24h": ("airgap", (3,), 20.0,
                        [PO("contact_resistance_factor", 3, 20.0, 86400.0)]),
    "loss_lower:6@30min": ("loss_lower", (), 6.0, [PO("loss_lower_factor", None, 6.0, 1800.0)]),
    "tc_open:7": ("tc_open", (7,), None, [SO(7, 1, 0.0, 0.0, 0.0)]),
    "tc_stuck:3,4@1h": ("tc_stuck", (3, 4), None, [SO(3, 2, 0.0, 0.0, 3600.0),
                                                   SO(4, 2, 0.0, 0.0, 3600.0)]),
    "tc_bias:15:-5": ("tc_bias", (15,), -5.0, [SO(15, 3, -5.0, 0.0, 0.0)]),
    "tc_drift:2:1.8@2h": ("tc_drift", (2,), 1.8, [SO(2, 3, 0.0, 0.0005, 7200.0)]),
    "btc_open:7": ("btc_open", (7,), None, [SO(7, 1, 0.0, 0.0, 0.0, True)]),
    "btc_stuck:12@5h": ("btc_stuck", (12,), None, [SO(12, 2, 0.0, 0.0, 18000.0, True)]),
    "btc_bias:3:-30": ("btc_bias", (3,), -30.0, [SO(3, 3, -30.0, 0.0, 0.0, True)]),
    "tc2_open:7": ("tc2_open", (7,), None, [SO(7, 1, 0.0, 0.0, 0.0, False, True)]),
    "tc2_stuck:5@1h": ("tc2_stuck", (5,), None, [SO(5, 2, 0.0, 0.0, 3600.0, False, True)]),
    "tc2_bias:15:20": ("tc2_bias", (15,), 20.0, [SO(15, 3, 20.0, 0.0, 0.0, False, True)]),
    "tc2_drift:2:-3.6@2h": ("tc2_drift", (2,), -3.6,
                            [SO(2, 3, 0.0, -0.001, 7200.0, False, True)]),
}


@pytest.mark.parametrize("spec", list(VALID))
def test_valid_form_parses_to_fault_and_overrides(spec):
    kind, zones, factor, overrides = VALID[spec]
    fault = parse_fault(spec)
    assert isinstance(fault, Fault)
    assert (fault.spec, fault.kind, fault.zones, fault.factor) == (spec, kind, zones, factor)
    assert fault.onset_s == overrides[0].onset_s
    got = fault.overrides()
    assert got == overrides
    assert [type(o) for o in got] == [type(o) for o in overrides]


def test_airgap_default_factor_is_20():
    assert AIRGAP_DEFAULT == 20.0
    assert parse_fault("airgap:3").factor == 20.0


def test_every_registered_kind_has_a_valid_example_here():
    """A new kind in FAULT_KINDS must get a row in VALID (and so a tested effect)."""
    assert {kind for kind, *_ in VALID.values()} == set(FAULT_KINDS)


@pytest.mark.parametrize("onset, seconds", [
    ("50h", 180000.0), ("30min", 1800.0), ("90s", 90.0), ("2d", 172800.0),
    ("1.5h", 5400.0), ("0s", 0.0), (".5h", 1800.0), ("1e2s", 100.0),
])
def test_onset_units(onset, seconds):
    fault = parse_fault(f"stuck_on:7@{onset}")
    assert fault.onset_s == pytest.approx(seconds, rel=1e-12, abs=0.0)
    assert fault.overrides() == [IO(7, True, fault.onset_s)]


def test_no_onset_means_from_t0():
    assert parse_fault("failed:7").onset_s == 0.0


@pytest.mark.parametrize("spec, kind, zones, factor, onset", [
    ("  stuck_on:7  ", "stuck_on", (7,), None, 0.0),
    (" stuck_on : 7 @ 50h ", "stuck_on", (7,), None, 180000.0),
    ("failed: 15, 16", "failed", (15, 16), None, 0.0),
    ("airgap:3: 5.5 @1h", "airgap", (3,), 5.5, 3600.0),
    ("loss_lower: 6", "loss_lower", (), 6.0, 0.0),
])
def test_whitespace_is_tolerated(spec, kind, zones, factor, onset):
    fault = parse_fault(spec)
    assert (fault.kind, fault.zones, fault.factor, fault.onset_s) == (kind, zones, factor, onset)


# spec -> substrings the message must contain (the bad part, and the allowed range or form)
INVALID = {
    "bogus:1": ["'bogus'", *FAULT_KINDS],
    "Failed:7": ["'Failed'"],
    "": ["unknown kind"],
    ":7": ["unknown kind"],
    "failed:0": ["zone 0", "1..20"],
    "failed:21": ["zone 21", "1..20"],
    "stuck_on:21": ["zone 21", "1..20"],
    "failed:-1": ["'-1'", "1..20"],
    "failed:x": ["'x'", "1..20"],
    "failed:7.5": ["'7.5'", "1..20"],
    "failed:7,": ["zone ''"],
    "failed:7,7": ["zone 7", "twice"],
    "stuck_off:3,4,3": ["zone 3", "twice"],
    "failed": ["failed", "needs arguments", "failed:Z"],
    "failed:": ["needs arguments", "failed:Z"],
    "loss_lower:": ["needs arguments", "loss_lower:FACTOR"],
    "airgap:3:nan": ["nan", "allowed range"],
    "airgap:3:inf": ["inf", "allowed range"],
    "airgap:3:-2": ["-2", "allowed range"],
    "airgap:3:0": ["factor 0", "allowed range"],
    "airgap:3:1e5": ["1e5", "allowed range"],
    "airgap:3:abc": ["'abc'", "not a number"],
    "airgap:3:": ["factor ''", "not a number"],
    "loss_lower:-1": ["-1", "allowed range (0, 1000]"],
    "loss_lower:2000": ["2000", "allowed range (0, 1000]"],
    "loss_lower:NaN": ["NaN", "allowed range"],
    "loss_upper:-inf": ["-inf", "allowed range"],
    "loss_upper:big": ["'big'", "not a number"],
    "failed:3:2": ["failed takes no factor", "failed:Z"],
    "stuck_on:3:2": ["stuck_on takes no factor", "stuck_on:Z"],
    "stuck_off:3:2": ["stuck_off takes no factor"],
    "airgap:3:5:6": ["too many", "airgap:Z[:FACTOR]"],
    "loss_lower:6:7": ["too many", "loss_lower:FACTOR"],
    "failed:7@50": ["'50'", "unit s, min, h or d"],
    "failed:7@50y": ["'50y'", "unit s, min, h or d"],
    "failed:7@-5h": ["'-5h'", "unit s, min, h or d"],
    "failed:7@h": ["'h'", "unit s, min, h or d"],
    "failed:7@1h@2h": ["'1h@2h'"],
    "failed:7@1e400h": ["1e400h", "not finite"],
    # An '@' with nothing after it is a typo, not "from t = 0" (currently accepted: bug).
    "failed:7@": ["onset", "unit s, min, h or d"],
}


@pytest.mark.parametrize("spec", list(INVALID))
def test_invalid_form_names_bad_part_and_lists_grammar(spec):
    with pytest.raises(FaultSpecError) as info:
        parse_fault(spec)
    message = str(info.value)
    assert repr(spec) in message  # the whole specification, as given
    for part in INVALID[spec]:
        assert part in message, f"{part!r} not in {message!r}"
    assert grammar_help() in message
    assert "stuck_on:Z" in message and "valid forms" in message


def test_fault_spec_error_is_a_value_error():
    assert issubclass(FaultSpecError, ValueError)


@pytest.mark.parametrize("specs, variable", [
    (["failed:7", "failed:7@10h"], "heater_failed_7"),
    (["airgap:3", "airgap:3:5"], "contact_resistance_factor_3"),
    (["stuck_on:7", "stuck_off:7@5h"], "heater_cmd_7"),
    (["stuck_on:7", "stuck_on:7"], "heater_cmd_7"),
    (["failed:15,16", "failed:16"], "heater_failed_16"),
    (["loss_lower:6", "loss_lower:7@5h"], "loss_lower_factor"),
])
def test_parse_faults_rejects_two_faults_setting_one_variable(specs, variable):
    with pytest.raises(FaultSpecError) as info:
        parse_faults(specs)
    message = str(info.value)
    assert variable in message
    assert all(repr(s) in message for s in specs)


def test_parse_faults_accepts_independent_faults():
    specs = ["failed:7", "stuck_on:8@1h", "stuck_off:17", "airgap:7:5", "loss_lower:6",
             "loss_upper:2@10h", "failed:15,16"]
    faults = parse_faults(specs)
    assert [f.spec for f in faults] == specs
    names = [o.variable for f in faults for o in f.overrides()]
    assert len(names) == len(set(names)) == 8


def test_parse_faults_empty_and_propagates_parse_errors():
    assert parse_faults([]) == []
    with pytest.raises(FaultSpecError, match="zone 21"):
        parse_faults(["failed:7", "stuck_on:21"])


@pytest.mark.parametrize("name", list(FAULT_KINDS))
def test_grammar_help_mentions_every_registered_kind(name):
    text = grammar_help()
    kind = FAULT_KINDS[name]
    assert kind.name == name
    assert kind.usage.split(":")[0] == name
    assert kind.usage in text
    assert kind.help in text


def test_grammar_help_explains_zones_and_onset():
    text = grammar_help()
    assert "1..20" in text
    assert "s, min, h or d" in text


@pytest.mark.parametrize("onset, dt, step", [
    (0.0, 60.0, 0),
    (3600.0, 60.0, 60),
    (3601.0, 60.0, 61),
    (3599.0, 60.0, 60),
    (1.0, 60.0, 1),
    (59.0, 60.0, 1),
    (60.0, 60.0, 1),
    (61.0, 60.0, 2),
    (180000.0, 60.0, 3000),
    (0.1 + 0.2, 0.1, 3),  # float noise must not push the onset a step later
    (5400.0, 30.0, 180),
])
def test_onset_step_is_first_step_at_or_after_onset(onset, dt, step):
    result = onset_step(onset, dt)
    assert isinstance(result, int)
    assert result == step


# --------------------------------------------------------------------------- one fault model
@pytest.mark.parametrize("spec", list(VALID))
def test_format_is_the_inverse_of_parse(spec):
    from turbineshell.faults import format_fault

    fault = parse_fault(spec)
    again = parse_fault(format_fault(fault))
    assert (again.kind, again.zones, again.factor, again.onset_s) == \
        (fault.kind, fault.zones, fault.factor, fault.onset_s)


def test_overrides_carry_zone_numbers_and_name_the_fmu_variable_only_at_the_boundary():
    (po,) = parse_fault("airgap:3:5").overrides()
    assert (po.field, po.zone, po.value, po.variable) == \
        ("contact_resistance_factor", 3, 5.0, "contact_resistance_factor_3")
    (io,) = parse_fault("stuck_on:7@1h").overrides()
    assert (io.zone, io.value, io.onset_s, io.variable) == (7, True, 3600.0, "heater_cmd_7")
    (loss,) = parse_fault("loss_lower:6").overrides()
    assert (loss.zone, loss.variable) == (None, "loss_lower_factor")


def test_a_fault_multiplies_a_varied_plant_and_sets_the_nominal_fmu_parameter():
    """One rule for both paths: on the nominal plant the override value is the factor
    (the FMU parameter), on a varied plant the fault multiplies the drawn factor."""
    from turbineshell.core import PlantConditions

    base = PlantConditions(n_zones=20).with_zone("contact_resistance_factor", 3, 1.25)
    fault = parse_fault("airgap:3:20")
    assert fault.apply(base).contact_resistance_factor[2] == 1.25 * 20.0
    assert fault.overrides()[0].value == 20.0
    assert fault.overrides(base)[0].value == 25.0
    assert parse_fault("failed:4").apply(base).heater_failed[3] is True
    assert parse_fault("stuck_on:4").apply(base) == base  # an input fault: plant unchanged


@pytest.mark.parametrize("kind, combo, factor, specs", [
    ("failed", (2, 5), 1.0, ["failed:2,5"]),
    ("stuck_on", (7,), 1.0, ["stuck_on:7"]),
    ("stuck_mixed", (3, 9), 1.0, ["stuck_on:3", "stuck_off:9"]),
    ("airgap", (1, 2), 20.0, ["airgap:1,2:20"]),
    ("loss_lower", (), 6.0, ["loss_lower:6"]),
    ("loss_upper", (), 2.0, ["loss_upper:2"]),
])
def test_campaign_rows_enumerate_faults_of_the_registry(kind, combo, factor, specs):
    from turbineshell.faults import forced_inputs, format_fault
    from turbineshell.scenarios import STUDY_KINDS, expected_latches, study_faults

    faults = study_faults(kind, combo, factor)
    assert [format_fault(f) for f in faults] == specs
    assert [(f.kind, f.zones) for f in faults] == \
        [(parse_fault(s).kind, parse_fault(s).zones) for s in specs]
    override = forced_inputs(faults)
    latches = expected_latches(faults)
    for f in faults:
        for z in f.zones:
            assert override[z - 1] == {"stuck_on": 1, "stuck_off": 0}.get(f.kind, -1)
            assert latches[z - 1] == FAULT_KINDS[f.kind].latch
    assert set(STUDY_KINDS) >= {"failed", "stuck_on", "stuck_mixed", "airgap", "loss_lower"}


# --------------------------------------------------------------------------- hardening
@pytest.mark.parametrize("spec, part", [
    ("failed:\uff17", "zone '\uff17'"),              # full-width 7
    ("stuck_on:\u0667", "zone '\u0667'"),            # Arabic-Indic 7
    ("failed:1\u0665", "zone '1\u0665'"),            # 1 then Arabic-Indic 5
    ("failed:7,\u0968", "zone '\u0968'"),            # Devanagari 2 in a list
    ("loss_lower:\u0666", "factor '\u0666'"),
    ("airgap:3:\uff12", "factor '\uff12'"),
    ("tc_bias:7:\u0665", "factor '\u0665'"),
    ("airgap:3:1_0", "factor '1_0'"),                # float() reads it as 10
    ("failed:7@\u0665h", "onset '\u0665h'"),
])
def test_numbers_in_other_digits_than_ascii_are_refused(spec, part):
    with pytest.raises(FaultSpecError) as info:
        parse_fault(spec)
    first = str(info.value).splitlines()[0]
    assert part in first, first
    assert repr(spec) in first


@pytest.mark.parametrize("specs, device, zone", [
    (["failed:7", "stuck_on:7"], "heater", 7),
    (["stuck_on:7@5h", "failed:7"], "heater", 7),
    (["failed:7", "stuck_off:7@50h"], "heater", 7),
    (["stuck_off:3", "failed:2,3"], "heater", 3),
    (["failed:15,16", "stuck_on:16@2h"], "heater", 16),
])
def test_a_zone_takes_at_most_one_heater_fault_and_the_message_names_both(specs, device, zone):
    with pytest.raises(FaultSpecError) as info:
        parse_faults(specs)
    message = str(info.value)
    assert len(message.splitlines()) == 1
    assert all(repr(s) in message for s in specs)
    assert f"the {device} of zone {zone}" in message
    assert "failed, stuck_on, stuck_off" in message


@pytest.mark.parametrize("specs, variable", [
    (["tc_open:7", "tc_stuck:7@5h"], "T_zone_7"),
    (["tc_bias:7:5", "tc_drift:7:1@2h"], "T_zone_7"),
    (["airgap:4", "airgap:4:2@10h"], "contact_resistance_factor_4"),
    (["btc_open:4", "btc_bias:4:-30@10h"], "T_blanket_4"),
])
def test_one_thermocouple_and_one_air_gap_fault_per_zone(specs, variable):
    with pytest.raises(FaultSpecError, match=variable) as info:
        parse_faults(specs)
    assert all(repr(s) in str(info.value) for s in specs)


@pytest.mark.parametrize("specs", [
    ["failed:7", "tc_open:7"],
    ["stuck_on:7", "airgap:7"],
    ["stuck_off:7", "tc_bias:7:5", "airgap:7:3"],
    ["failed:7", "stuck_on:8"],
    ["tc_stuck:3@1h", "tc_drift:4:0.5"],
    ["tc_drift:7:0.5", "btc_bias:7:-30", "airgap:7", "stuck_on:7"],
    ["loss_lower:6", "loss_upper:2", "failed:15"],
])
def test_faults_of_different_devices_or_zones_combine(specs):
    assert [f.spec for f in parse_faults(specs)] == specs


@pytest.mark.parametrize("spec", ["loss_lower:0", "loss_upper:0", "loss_lower:0.0",
                                  "loss_lower:-0", "loss_upper:0e5", "loss_lower:-1e-9"])
def test_a_loss_factor_of_zero_or_below_is_refused(spec):
    with pytest.raises(FaultSpecError, match=r"outside the allowed range \(0, 1000\]"):
        parse_fault(spec)


def test_the_factor_ranges_are_the_plant_conditions_and_their_ends_are_accepted():
    from turbineshell.core import PlantConditions

    assert FAULT_KINDS["loss_lower"].factor_range == PlantConditions.FACTOR_RANGE
    assert FAULT_KINDS["loss_upper"].factor_range == PlantConditions.FACTOR_RANGE
    assert FAULT_KINDS["airgap"].factor_range == PlantConditions.CONTACT_RANGE
    lo, hi = PlantConditions.FACTOR_RANGE
    assert parse_fault(f"loss_lower:{hi:g}").factor == hi
    assert parse_fault("loss_lower:1e-3").factor == 1e-3
    c_lo, c_hi = PlantConditions.CONTACT_RANGE
    assert parse_fault(f"airgap:3:{c_lo:g}").factor == c_lo
    assert parse_fault(f"airgap:3:{c_hi:g}").factor == c_hi


def test_excerpt_repeats_a_short_text_and_cuts_a_long_one():
    from turbineshell.faults import EXCERPT_CHARS, excerpt

    assert excerpt("a" * EXCERPT_CHARS) == repr("a" * EXCERPT_CHARS)
    long = "b" * (EXCERPT_CHARS + 1)
    assert excerpt(long) == f"{'b' * (EXCERPT_CHARS - 3)!r}... ({EXCERPT_CHARS + 1} characters)"


@pytest.mark.parametrize("spec", [
    "failed:" + "7" * 100_000,            # int() would refuse over 4300 digits
    "x" * 100_000,
    "loss_lower:" + "9" * 100_000,
    "stuck_on:7@" + "5" * 100_000 + "h",
    "airgap:3:" + "a" * 100_000,
])
def test_a_long_specification_is_echoed_as_a_short_excerpt(spec):
    with pytest.raises(FaultSpecError) as info:
        parse_fault(spec)
    first = str(info.value).splitlines()[0]
    assert len(first) < 400, len(first)
    assert f"... ({len(spec)} characters)" in first
    assert str(info.value).endswith(grammar_help())
