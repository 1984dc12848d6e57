"""World parameters (design §4): one typed object, every field with its unit, settable by name.

``WorldParams.from_params(request.world)`` builds the parameters of a run from the request's
``world`` map. Unknown names are refused with a message that lists the valid ones; values are
checked for type and range. ``docs/world_sim.md`` holds the same table (``param_table()`` prints it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


def _p(default: float | int, unit: str, doc: str, lo: float = 0.0, hi: float = math.inf) -> Any:
    """A parameter field: default, unit and meaning (used for checking and for the docs table)."""
    return field(default=default, metadata={"unit": unit, "doc": doc, "lo": lo, "hi": hi})


@dataclass(frozen=True)
class WorldParams:
    """Every tunable number of the world; defaults are the reference lab of docs/world_sim.md."""

    # -- time ------------------------------------------------------------------------------
    cycle_s: float = _p(0.5, "s", "control cycle (design §2)", 0.01, 10.0)
    substeps: int = _p(10, "1", "physics sub-steps per control cycle", 1, 200)
    spin_up_s: float = _p(60.0, "s", "plume spin-up before cycle k = 0", 0.0, 3600.0)
    # -- fan fields M and S ----------------------------------------------------------------
    fan_speed_m_s: float = _p(1.3, "m/s", "jet speed at the fan head", 0.05, 10.0)
    fan_decay_length_m: float = _p(
        5.0, "m", "jet speed decay U(s) = U0 / (1 + s/L); 0 = no decay", 0.0, 1e3
    )
    fan_period_s: float = _p(24.0, "s", "fan oscillation period (study: 6, 12, 24, 48)", 0.1, 1e4)
    fan_scope_m_deg: float = _p(30.0, "deg", "full oscillation scope of field M", 0.0, 180.0)
    fan_scope_s_deg: float = _p(90.0, "deg", "full oscillation scope of field S", 0.0, 180.0)
    fan_dir_noise_deg: float = _p(5.0, "deg", "OU noise on the emitted direction, std", 0.0, 90.0)
    fan_dir_noise_tau_s: float = _p(2.0, "s", "OU direction noise time scale", 0.01, 1e4)
    fan_speed_noise_cv: float = _p(0.12, "1", "OU noise on the emitted speed, std / mean", 0.0, 0.9)
    fan_speed_noise_tau_s: float = _p(2.0, "s", "OU speed noise time scale", 0.01, 1e4)
    fan_jet_half_width_deg: float = _p(
        12.0, "deg", "fan jet spreading: far-field half-width at half maximum", 0.5, 80.0
    )
    fan_head_radius_m: float = _p(
        0.2, "m", "fan jet half-width at the head (head radius)", 0.0, 2.0
    )
    # -- natural ventilation N -------------------------------------------------------------
    nat_speed_m_s: float = _p(0.9, "m/s", "inflow speed at the door and window", 0.05, 10.0)
    nat_decay_length_m: float = _p(6.0, "m", "inflow speed decay length; 0 = no decay", 0.0, 1e3)
    nat_meander_deg: float = _p(20.0, "deg", "OU meander of each inlet's direction, std", 0.0, 90.0)
    nat_meander_tau_s: float = _p(15.0, "s", "inlet meander time scale", 0.01, 1e4)
    nat_shared_meander_deg: float = _p(
        15.0, "deg", "OU meander common to both inlets (the outside wind), std", 0.0, 90.0
    )
    nat_shared_meander_tau_s: float = _p(40.0, "s", "common meander time scale", 0.01, 1e4)
    nat_gust_cv: float = _p(0.35, "1", "OU gusts on the inflow speed, std / mean", 0.0, 0.9)
    nat_gust_tau_s: float = _p(4.0, "s", "gust time scale", 0.01, 1e4)
    nat_jet_half_width_deg: float = _p(
        20.0, "deg", "door/window inflow spreading: far-field half-width at half maximum", 0.5, 80.0
    )
    nat_opening_half_width_m: float = _p(
        0.5, "m", "door/window inflow half-width at the opening", 0.0, 2.0
    )
    # -- all fields ------------------------------------------------------------------------
    air_dir_noise_deg: float = _p(
        4.0,
        "deg",
        "OU direction noise carried with jet air (speed-noise time scale), std",
        0.0,
        45.0,
    )
    jet_entrainment: float = _p(
        0.2, "1", "crosswind inflow towards a jet outside it, fraction of U(s)", 0.0, 1.0
    )
    room_flow_m_s: float = _p(0.1, "m/s", "background room flow, rms (uniform OU vector)", 0.0, 2.0)
    room_flow_tau_s: float = _p(10.0, "s", "room flow time scale", 0.01, 1e4)
    # -- computed airflow (airflow = "cfd", docs/world_sim.md) --------------------------------
    airflow: str = field(
        default="kinematic",
        metadata={
            "unit": "-",
            "doc": "the air: 'kinematic' jets (wind.py) or 'cfd', a cached 2-D flow solution",
            "choices": ("kinematic", "cfd"),
        },
    )
    cfd_cell_m: float = _p(0.1, "m", "cfd: grid cell side", 0.02, 1.0)
    cfd_mixing_length_m: float = _p(
        0.3,
        "m",
        "cfd: mixing length l_m of the eddy viscosity nu_t = l_m^2 x strain rate",
        0.0,
        1.0,
    )
    cfd_spin_up_s: float = _p(
        48.0,
        "s",
        "cfd: solver spin-up before recording, rounded up to whole fan periods",
        0.0,
        3600.0,
    )
    cfd_record_s: float = _p(
        48.0,
        "s",
        "cfd: recorded flow (repeated in a run), rounded up to whole fan periods",
        0.1,
        3600.0,
    )
    # -- plume (Farrell et al. 2002 filament model) ----------------------------------------
    release_rate_hz: float = _p(20.0, "puffs/s", "Poisson puff release rate", 0.0, 1e4)
    puff_r0_m: float = _p(0.02, "m", "puff radius at release", 1e-4, 1.0)
    puff_growth_m2_s: float = _p(3e-3, "m^2/s", "gamma: r^2 = r0^2 + gamma t", 0.0, 1.0)
    rel_dispersion_m_sqrt_s: float = _p(
        0.1, "m/sqrt(s)", "sigma: puff centre random walk, displacement sigma sqrt(dt)", 0.0, 10.0
    )
    puff_amount_ppm_m3: float = _p(
        0.1, "ppm m^3", "Q: puff content; C = sum Q/((2 pi)^1.5 r^3) exp(-d^2/2r^2)", 0.0, 1e6
    )
    max_puffs: int = _p(50_000, "puffs", "hard cap on live puffs (release stops there)", 1, 10**7)
    # -- gas sensor (asymmetric first-order lag, 10-bit ADC) -------------------------------
    tau_rise_s: float = _p(3.0, "s", "sensor time constant while the input is above it", 0.01, 1e3)
    tau_decay_s: float = _p(15.0, "s", "sensor time constant while it recovers", 0.01, 1e3)
    adc_baseline_counts: float = _p(40.0, "counts", "clean-air reading", 0.0, 1023.0)
    adc_gain_counts_per_ppm: float = _p(4.0, "counts/ppm", "sensor response slope", 0.0, 1e6)
    adc_noise_counts: float = _p(
        1.0, "counts", "white noise std before quantisation (design §3.1 margin basis)", 0.0, 100.0
    )
    # -- anemometer ------------------------------------------------------------------------
    anemo_dir_noise_deg: float = _p(5.0, "deg", "direction noise std", 0.0, 90.0)
    anemo_speed_noise_m_s: float = _p(0.05, "m/s", "speed noise std", 0.0, 5.0)
    # -- overhead camera -------------------------------------------------------------------
    cam_pos_noise_m: float = _p(0.015, "m", "pose position noise std per axis", 0.0, 0.5)
    cam_heading_noise_deg: float = _p(2.0, "deg", "pose heading noise std", 0.0, 90.0)
    cam_miss_prob: float = _p(0.02, "1", "chance a robot's fix is missing in a frame", 0.0, 1.0)
    # -- robots ----------------------------------------------------------------------------
    robot_radius_m: float = _p(0.15, "m", "robot disc radius", 0.01, 0.5)
    source_radius_m: float = _p(
        0.45, "m", "the referee's call: this close to the source, a robot has found it", 0.0, 5.0
    )
    v_max_m_s: float = _p(0.15, "m/s", "speed bound on abs(v) (design §3.6)", 0.0, 5.0)
    turn_rate_deg_s: float = _p(
        30.0,
        "deg/s",
        "turn-rate bound on abs(omega); 0, inf or 'instant' = unbounded",
        0.0,
        math.inf,
    )

    @property
    def dt_s(self) -> float:
        """Physics sub-step, seconds."""
        return self.cycle_s / self.substeps

    @property
    def turn_rate_rad_s(self) -> float:
        """The turn-rate bound in rad/s; ``inf`` when turning is instant."""
        if self.turn_rate_deg_s == 0.0 or math.isinf(self.turn_rate_deg_s):
            return math.inf
        return math.radians(self.turn_rate_deg_s)

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> WorldParams:
        """Build from a name -> value map; raise ValueError naming the bad entry and the valid names."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for name, raw in values.items():
            if name not in fields:
                raise ValueError(
                    f"unknown world parameter {name!r}; valid names: {', '.join(sorted(fields))}"
                )
            kwargs[name] = _coerce(fields[name], raw)
        return cls(**kwargs)


def _coerce(f: dataclasses.Field[Any], raw: Any) -> float | int | str:
    choices = f.metadata.get("choices")
    if choices is not None:
        if not isinstance(raw, str) or raw.strip().lower() not in choices:
            raise ValueError(
                f"world parameter {f.name}: {raw!r} is not one of {', '.join(choices)}"
            )
        return str(raw.strip().lower())
    lo, hi, unit = f.metadata["lo"], f.metadata["hi"], f.metadata["unit"]
    if f.name == "turn_rate_deg_s" and isinstance(raw, str):
        if raw.strip().lower() in ("instant", "inf"):
            return math.inf
        raise ValueError(f"turn_rate_deg_s: {raw!r} is not a number or 'instant'")
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise ValueError(f"world parameter {f.name}: {raw!r} is not a number ({unit})")
    value: float | int
    if isinstance(f.default, int):
        if isinstance(raw, float) and not raw.is_integer():
            raise ValueError(f"world parameter {f.name}: {raw!r} must be a whole number")
        value = int(raw)
    else:
        value = float(raw)
    if math.isnan(value) or not lo <= value <= hi:
        raise ValueError(f"world parameter {f.name}: {raw!r} outside [{lo}, {hi}] {unit}")
    return value


def param_table() -> str:
    """The parameter table in Markdown (name, default, unit, meaning)."""
    rows = ["| name | default | unit | meaning |", "|---|---|---|---|"]
    rows += [
        f"| `{f.name}` | {f.default} | {f.metadata['unit']} | {f.metadata['doc']} |"
        for f in dataclasses.fields(WorldParams)
    ]
    return "\n".join(rows)
