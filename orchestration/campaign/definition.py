"""A campaign's definition: the TOML file, its rows and the chunks the work is cut into."""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

from turbineshell.core.sensors import NOISE_RANGE_K, RESOLUTION_RANGE_K
from turbineshell.scenarios import INPUT_KINDS, SECOND_ROW_KINDS, StudyRow

__all__ = ["MAX_CHUNK_SIZE", "MAX_DURATION_H", "MAX_ROW_SCENARIOS", "MAX_SCENARIOS", "MAX_STEPS",
           "Campaign", "CampaignError", "Chunk", "groups", "load_campaign", "plan", "resolve"]

# The limits of a campaign, all in one place. They are checked when the definition is
# loaded (:func:`load_campaign`; the chunk size by the command line), from counts
# (``math.comb``) and never by enumerating, so a request over a limit is refused before
# anything is planned, allocated or simulated. Every shipped campaign is well inside:
# campaigns/paper.toml has 22,879 scenarios (its largest row, 5 failed, 15,504), 300 h
# at 60 s (18,000 steps); k1-4.toml 6,195 and sensors.toml 1,790 scenarios, the same
# duration and step.

#: Scenarios of a campaign, all rows [-]: 44 times the paper's study, about 3.6 h of
#: the robust kernel on two cores (78 cooldowns/s, docs/campaign.md) and ~1 GB of store.
MAX_SCENARIOS = 1_000_000
#: Scenarios of one row (combinations x draws) [-]: room for the largest combination
#: row with one draw (10 of 20 zones, 184,756 combinations), 16 times the paper's
#: largest row.
MAX_ROW_SCENARIOS = 250_000
#: Simulated duration of every scenario [h]: ten times the paper's 300 h cooldown.
MAX_DURATION_H = 3_000.0
#: Steps of one simulated run [-], the same limit as run.py's
#: (:data:`orchestration.case.study.MAX_STEPS`): the normaliser's uncontrolled cooldown
#: (``max(300 h, duration_h)`` at ``step_s``) keeps every step, about 0.8 GB at 1.08
#: million steps (300 h at 1 s).
MAX_STEPS = 1_200_000
#: Scenarios of one chunk (``--chunk-size``) [-]: a chunk is one batch in memory (about
#: 10 kB per scenario with its rows), so 50,000 is ~0.5 GB; more than the paper's
#: largest batch group (22,289 heater-input scenarios of draw 1), so one chunk a group
#: stays possible.
MAX_CHUNK_SIZE = 50_000


class CampaignError(ValueError):
    """A campaign file or option that cannot be used; the message says why."""


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign definition."""

    name: str
    seed: int
    draws: int
    duration_s: float
    dt_s: float
    rows: tuple[StudyRow, ...]
    controller: str = "robust"
    isolation: bool = True
    #: The controller's hardware option of thermocouples on the four end cells
    #: (``ControllerParameters.end_cell_thermocouples``).
    end_cell_thermocouples: bool = False
    #: The controller's hardware option of a duplex thermocouple in each zone
    #: (``ControllerParameters.duplex_thermocouples``).
    duplex_thermocouples: bool = False
    #: The thermocouples' transmitters: noise [K] and quantisation step [K] of every zone
    #: and blanket reading (:class:`~turbineshell.core.sensors.SensorNoise`; 0: exact).
    noise_K: float = 0.0
    resolution_K: float = 0.0

    @property
    def n_scenarios(self) -> int:
        """Scenarios of all rows."""
        return sum(r.n_scenarios for r in self.rows)

    def to_json(self) -> str:
        """The definition as canonical JSON (what a store is bound to); the end-cell
        thermocouples only when fitted (so that the definitions of stores written before
        the option existed still match, and a store of one setting refuses the other)."""
        fields = {"name": self.name, "seed": self.seed, "draws": self.draws,
                  "duration_s": self.duration_s, "dt_s": self.dt_s,
                  "controller": self.controller, "isolation": self.isolation,
                  "rows": [_row_json(r) for r in self.rows]}
        if self.end_cell_thermocouples:
            fields["end_cell_thermocouples"] = True
        if self.duplex_thermocouples:  # as the end cells: old stores still match
            fields["duplex_thermocouples"] = True
        if self.noise_K or self.resolution_K:  # as the end cells: old stores still match
            fields["noise_K"], fields["resolution_K"] = self.noise_K, self.resolution_K
        return json.dumps(fields, sort_keys=True)

    def plant(self):
        """``(ShellParameters, HotShutdownProfile)``: the preset with this campaign's
        isolation-contactor setting."""
        from dataclasses import replace

        from turbineshell.core import preset

        params, profile = preset()
        return replace(params, isolation_contactors=self.isolation), profile

    def controller_parameters(self, params):
        """The campaign's controller for plant ``params``, with the campaign's end-cell
        thermocouples, its thermocouple check set for the campaign's transmitters."""
        from dataclasses import replace

        from turbineshell.core.controller import controller_preset

        return replace(controller_preset(self.controller, params),
                       end_cell_thermocouples=self.end_cell_thermocouples,
                       duplex_thermocouples=self.duplex_thermocouples,
                       transmitter_noise_K=self.noise_K,
                       transmitter_resolution_K=self.resolution_K)


@dataclass(frozen=True)
class Chunk:
    """One unit of work: scenarios ``[start, stop)`` of one batch group.

    Group ``inputs|D`` holds every scenario of draw number ``D`` whose faults
    only change heater inputs (failed and stuck-on rows, in file order). A row
    whose faults change the matrix (air gaps, losses) is a group of its own over
    all its draws and combinations. The grouping fixes the chunk ids (what a
    resume matches); it no longer means a shared system: every scenario has its
    own draw, so only the nominal plant (``inputs|0``) is shared, and the
    compiled engine steps each scenario on its own either way.
    """

    group: str
    start: int
    stop: int

    @property
    def id(self) -> str:
        """Stable name of the chunk in the store: group, start and stop."""
        return f"{self.group}|{self.start}-{self.stop}"

    @property
    def size(self) -> int:
        """Number of scenarios in the chunk."""
        return self.stop - self.start


def _draws_of(row: StudyRow) -> range:
    return range(1, row.draws + 1) if row.draws else range(0, 1)


def groups(campaign: Campaign) -> dict[str, list[tuple[StudyRow, tuple[int, ...]]]]:
    """Each batch group as segments ``(row, draws)``, in a fixed order."""
    out: dict[str, list] = {}
    for row in campaign.rows:
        if row.kind in INPUT_KINDS:
            for d in _draws_of(row):
                out.setdefault(f"inputs|{d}", []).append((row, (d,)))
        else:
            out[row.name] = [(row, tuple(_draws_of(row)))]
    return out


def resolve(segments, start: int, stop: int) -> list[tuple[StudyRow, int, int]]:
    """Scenarios ``[start, stop)`` of a group as ``(row, combination, draw)``."""
    scenarios, offset = [], 0
    for row, draws in segments:
        for draw in draws:
            n = row.n_combinations
            lo, hi = max(start - offset, 0), min(stop - offset, n)
            scenarios += [(row, c, draw) for c in range(lo, hi)]
            offset += n
    return scenarios


_CAMPAIGN_KEYS = {"name", "seed", "draws", "duration_h", "step_s", "controller", "isolation",
                  "end_cell_thermocouples", "duplex_thermocouples", "noise_K", "resolution_K"}
_ROW_KEYS = {"name", "kind", "k", "factor", "draws", "paper_pct", "onset"}


def load_campaign(path: Path, draws: int | None = None, seed: int | None = None,
                  rows: list[str] | None = None, controller: str | None = None,
                  isolation: bool | None = None, end_cell_thermocouples: bool | None = None,
                  duplex_thermocouples: bool | None = None, noise_K: float | None = None,
                  resolution_K: float | None = None
                  ) -> Campaign:
    """Parse and validate a campaign file (and command-line overrides)."""
    from turbineshell.core.controller import CONTROLLER_NAMES, DEFAULT_CONTROLLER

    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise CampaignError(f"campaign file {path}: {err}") from None
    head = data.get("campaign")
    if not isinstance(head, dict):
        raise CampaignError(f"campaign file {path}: missing [campaign] table")
    unknown = set(head) - _CAMPAIGN_KEYS
    if unknown:
        raise CampaignError(f"campaign file {path}: unknown [campaign] keys {sorted(unknown)}; "
                            f"valid keys are {sorted(_CAMPAIGN_KEYS)}")
    where = f"campaign file {path}"
    n_draws = _integer(head.get("draws", 1) if draws is None else draws, f"{where}: draws", 0)
    entries = _parse_rows(data.get("row", []), n_draws, draws is not None, where)
    if rows:
        known = {row.name for _, _, row in entries}
        missing = [r for r in rows if r not in known]
        if missing:
            raise CampaignError(f"--rows {missing} not in {path}: rows are {sorted(known)}")
        entries = [e for e in entries if e[2].name in rows]
    if not entries:
        raise CampaignError(f"campaign file {path}: no [[row]] entries")
    parsed = [row for _, _, row in entries]
    names = [r.name for r in parsed]
    if len(set(names)) != len(names):
        raise CampaignError(f"campaign file {path}: row names must be unique, got {names}")
    for index, draws_key, row in entries:
        _check_row_size(row, index, draws_key, where)
    total = sum(r.n_scenarios for r in parsed)
    if total > MAX_SCENARIOS:
        sizes = ", ".join(f"{r.name!r} {r.n_scenarios:,}" for r in parsed)
        raise CampaignError(f"{where}: {total:,} scenarios in all ({sizes}): at most "
                            f"{MAX_SCENARIOS:,} per campaign (MAX_SCENARIOS); lower draws or "
                            "run fewer rows (--rows)")
    hours = _number(head.get("duration_h", 300), f"{where}: duration_h")
    dt_s = _number(head.get("step_s", 60), f"{where}: step_s")
    if hours <= 0 or dt_s <= 0:
        raise CampaignError(f"{where}: duration_h = {hours:g} and step_s = {dt_s:g} must both "
                            "be positive")
    _check_duration(hours, dt_s, where)
    duration_s = hours * 3600.0
    steps = duration_s / dt_s
    if steps < 1 or abs(steps - round(steps)) > 1e-9 * steps:
        raise CampaignError(f"{where}: duration_h = {hours:g} h is not a whole number (>= 1) "
                            f"of step_s = {dt_s:g} s steps")
    seed_value = _integer(head.get("seed", 0) if seed is None else seed, f"{where}: seed", 0)
    name = head.get("controller", DEFAULT_CONTROLLER) if controller is None else controller
    if name not in CONTROLLER_NAMES:
        raise CampaignError(f"{where}: controller = {name!r} is unknown: valid controllers "
                            f"are {', '.join(CONTROLLER_NAMES)}")
    isolated = head.get("isolation", True) if isolation is None else isolation
    if not isinstance(isolated, bool):
        raise CampaignError(f"{where}: isolation = {isolated!r} must be true or false")
    end_cells = (head.get("end_cell_thermocouples", False) if end_cell_thermocouples is None
                 else end_cell_thermocouples)
    if not isinstance(end_cells, bool):
        raise CampaignError(f"{where}: end_cell_thermocouples = {end_cells!r} must be a TOML "
                            "bool: true or false (unquoted)")
    duplex = (head.get("duplex_thermocouples", False) if duplex_thermocouples is None
              else duplex_thermocouples)
    if not isinstance(duplex, bool):
        raise CampaignError(f"{where}: duplex_thermocouples = {duplex!r} must be a TOML "
                            "bool: true or false (unquoted)")
    second = [r for r in parsed if r.kind in SECOND_ROW_KINDS]
    if second and not duplex:
        raise CampaignError(f"{where}: row {second[0].name!r} of kind {second[0].kind} fails "
                            "the second elements of duplex thermocouples: it needs "
                            "duplex_thermocouples = true (or --duplex-thermocouples)")
    transmitters = {}
    for key, given, limits in (("noise_K", noise_K, NOISE_RANGE_K),
                               ("resolution_K", resolution_K, RESOLUTION_RANGE_K)):
        value = head.get(key, 0.0) if given is None else given
        transmitters[key] = _number(value, f"{where}: {key}")
        if not limits[0] <= transmitters[key] <= limits[1]:
            raise CampaignError(f"{where}: {key} = {transmitters[key]:g} K is outside the "
                                f"allowed range [{limits[0]:g}, {limits[1]:g}] K")
    return Campaign(name=str(head.get("name", Path(path).stem)), seed=seed_value,
                    draws=n_draws, duration_s=duration_s, dt_s=dt_s, rows=tuple(parsed),
                    controller=name, isolation=isolated, end_cell_thermocouples=end_cells,
                    duplex_thermocouples=duplex, **transmitters)


def _parse_rows(raws, n_draws: int, overridden: bool,
                where: str) -> list[tuple[int, str, StudyRow]]:
    """The ``[[row]]`` tables as ``(index, draws key, row)``: the 1-based index in the file
    and where the row's draws came from (``--draws``, its own ``draws``, the campaign's)."""
    if not isinstance(raws, list) or not all(isinstance(r, dict) for r in raws):
        raise CampaignError(f"{where}: row = {str(raws)[:60]} must be [[row]] tables")
    entries = []
    for i, raw in enumerate(raws, start=1):
        unknown = set(raw) - _ROW_KEYS
        if unknown:
            raise CampaignError(f"{where}: row {i}: unknown keys {sorted(unknown)}; valid "
                                f"keys are {sorted(_ROW_KEYS)}")
        try:
            row_draws = n_draws if overridden else raw.get("draws", n_draws)
            paper = raw.get("paper_pct")
            row = StudyRow(
                name=str(raw["name"]), kind=str(raw["kind"]),
                k=_integer(raw.get("k", 0), f"{where}: row {i}: k", 0),
                factor=_number(raw.get("factor", 1.0), f"{where}: row {i}: factor"),
                draws=_integer(row_draws, f"{where}: row {i}: draws", 0),
                paper_pct=None if paper is None else _number(paper, f"{where}: row {i}: "
                                                                   "paper_pct"),
                onset_s=_onset(raw["onset"], f"{where}: row {i}: onset") if "onset" in raw
                else 0.0)
        except KeyError as err:
            raise CampaignError(f"{where}: row {i} needs {err}") from None
        except (TypeError, ValueError) as err:
            raise CampaignError(f"{where}: row {i}: {err}") from None
        key = "--draws" if overridden else ("draws" if "draws" in raw else "[campaign] draws")
        entries.append((i, key, row))
    return entries


def _check_row_size(row: StudyRow, index: int, draws_key: str, where: str) -> None:
    """Refuse a row of more than :data:`MAX_ROW_SCENARIOS` scenarios (counted, not
    enumerated), naming its k, its draws (and where they came from) and the limit."""
    if row.n_scenarios <= MAX_ROW_SCENARIOS:
        return
    draws = f"{draws_key} {row.draws}" if draws_key.startswith("--") else \
        f"{draws_key} = {row.draws}"
    what = f"k = {row.k}, {draws}" if row.n_combinations > 1 else draws
    raise CampaignError(
        f"{where}: row {index} {row.name!r}: {what} make {row.n_scenarios:,} scenarios "
        f"({row.n_combinations:,} combinations x {max(row.draws, 1):,} draws): at most "
        f"{MAX_ROW_SCENARIOS:,} per row (MAX_ROW_SCENARIOS)")


def _check_duration(hours: float, dt_s: float, where: str) -> None:
    """Refuse a duration over :data:`MAX_DURATION_H`, or a step that makes a run (the
    normaliser's cooldown, at least 300 h, included) over :data:`MAX_STEPS` steps."""
    from orchestration.case.baseline import BASELINE_HOURS

    if hours > MAX_DURATION_H:
        raise CampaignError(f"{where}: duration_h = {hours:g} h is too long: at most "
                            f"{MAX_DURATION_H:g} h (MAX_DURATION_H)")
    longest = max(hours, BASELINE_HOURS)
    steps = longest * 3600.0 / dt_s
    if steps > MAX_STEPS * (1 + 1e-9):  # (1 + 1e-9): 300 h at 0.9 s is exactly the limit
        why = "" if hours >= BASELINE_HOURS else \
            f" (the normaliser's uncontrolled cooldown runs {BASELINE_HOURS:g} h)"
        raise CampaignError(f"{where}: step_s = {dt_s:g} s makes {steps:,.0f} steps over "
                            f"{longest:g} h{why}: at most {MAX_STEPS:,} steps (MAX_STEPS); "
                            f"use step_s >= {longest * 3600.0 / MAX_STEPS:g}")


def _row_json(row: StudyRow) -> dict:
    """A row's fields; an onset only when it has one (so that the definitions of stores
    written before rows had onsets still match)."""
    fields = asdict(row)
    if not fields["onset_s"]:
        del fields["onset_s"]
    return fields


def _onset(value, what: str) -> float:
    """A row's ``onset``: a time with its unit, as the fault grammar writes it ("5h")."""
    from turbineshell.faults import FaultSpecError, parse_time

    if not isinstance(value, str):
        raise CampaignError(f"{what} = {value!r} must be a time with a unit, e.g. \"5h\"")
    try:
        return parse_time(value)
    except FaultSpecError as err:
        raise CampaignError(f"{what}: {str(err).splitlines()[0]}") from None


def _integer(value, what: str, minimum: int) -> int:
    """A whole number >= ``minimum`` (TOML ints, or floats with no fraction)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and not value.is_integer()) or value < minimum:
        raise CampaignError(f"{what} = {value!r} is not a whole number >= {minimum}")
    return int(value)


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CampaignError(f"{what} = {value!r} is not a finite number")
    return float(value)


def plan(campaign: Campaign, chunk_size: int) -> list[Chunk]:
    """All chunks, in a fixed order."""
    chunks = []
    for group, segments in groups(campaign).items():
        total = sum(row.n_combinations * len(draws) for row, draws in segments)
        for start in range(0, total, chunk_size):
            chunks.append(Chunk(group, start, min(start + chunk_size, total)))
    return chunks
