"""The brains' parameters: `BrainParams` (proto/src/brain.rs) as these brains take it — which
fields there are, in which order, of which kind and with which choices, all derived from the
generated `swarmstep.models.BrainParams`; their checks (`parse_params`, as
`BrainParams::validate`), the CS weights they start from (the checked-in pre-trained ones read
as client-sdk/src/weights.rs reads them), and the JSON text serde writes of them
(`reference_json`), which the Rust brain's state hash covers.

Invariant: no field is named here by hand but the two `OTHER_FIELDS` that `parse_params` checks
by name, and no choice but what these brains do not implement (`NOT_IMPLEMENTED`). A field this
package's models do not know, or one no kind here covers, is refused, never ignored.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import struct
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NoReturn

from .. import models
from ..models import AdaptationRule, Exploration, Inactivation, StdpGate

# ---------------------------------------------------------------------------------------------
# The fields, from the generated model
# ---------------------------------------------------------------------------------------------

#: Choices of the generated enums that these brains do not implement: `team` sizes ΔV_H from the
#: team, so the server resolves it into `paper` (`ScenarioConfig::brain_params`) before a brain
#: sees it, and the Rust brain refuses it too (`SpikingBrain::new`).
NOT_IMPLEMENTED: dict[str, tuple[str, ...]] = {"adaptation_rule": ("team",)}
#: The fields that are neither a number nor a choice, each checked by name in `parse_params`:
#: the CS weights' start (`CsWeights`) and the STDP switch.
OTHER_FIELDS: tuple[str, ...] = ("cs_weights", "stdp_enabled")

#: Each field's type in the generated model (`float`, `int`, a `Literal` of the enum's choices,
#: or another), its `| None` (every field has a default) taken off.
_TYPES: dict[str, Any] = {
    k: next((a for a in typing.get_args(t) if a is not type(None)), t)
    for k, t in typing.get_type_hints(models.BrainParams).items()
}

#: Every field of `BrainParams` in the order serde writes them (the Rust struct's), which the
#: Rust brain's state hash covers (`reference_json`): the generated dataclass's fields, which
#: tools/gen_models.py puts in the order of the server's own answer (the OpenAPI document lists
#: them alphabetically). `raw` is the generator's copy of the JSON object, no field.
FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(models.BrainParams) if f.name != "raw"
)
#: Every numeric field (`f64` in Rust), in `FIELDS` order.
NUMERIC_FIELDS: tuple[str, ...] = tuple(k for k in FIELDS if _TYPES[k] is float)
#: The fields that are whole numbers (`u32` in Rust).
INTEGER_FIELDS: tuple[str, ...] = tuple(k for k in FIELDS if _TYPES[k] is int)
#: The fields that name a choice (a Rust enum), and the choices these brains implement: the
#: generated enum's, in its order, less `NOT_IMPLEMENTED`.
CHOICE_FIELDS: dict[str, tuple[str, ...]] = {
    k: tuple(c for c in typing.get_args(_TYPES[k]) if c not in NOT_IMPLEMENTED.get(k, ()))
    for k in FIELDS
    if typing.get_origin(_TYPES[k]) is Literal
}
#: Fields of the generated model that no kind above covers: refused by `parse_params` (a test
#: keeps this empty).
UNHANDLED_FIELDS: tuple[str, ...] = tuple(
    k
    for k in FIELDS
    if k not in NUMERIC_FIELDS
    and k not in INTEGER_FIELDS
    and k not in CHOICE_FIELDS
    and k not in OTHER_FIELDS
)


def unhandled(value: NoReturn) -> NoReturn:
    """The end of a dispatch over a choice: mypy (strict) fails at this call while a choice of
    the generated enum is left unhandled, so a choice added to a Rust enum fails the type check
    until the brains implement it or `NOT_IMPLEMENTED` names it."""
    raise AssertionError(f"unhandled choice {value!r}")


# ---------------------------------------------------------------------------------------------
# Parameters as the brains use them
# ---------------------------------------------------------------------------------------------


class BrainConfigError(ValueError):
    """The setup asks for something this brain does not implement, or is malformed. The
    message names the field as `brain.<field>` (or `setup.<key>`)."""


@dataclass(frozen=True)
class Params:
    """`BrainParams` as the brains use them: every numeric field as a float, plus the
    resolved CS weights, the STDP switches and the choices."""

    values: dict[str, float]
    cs_to_visln: tuple[float, float, float]
    cs_to_visrn: tuple[float, float, float]
    stdp_enabled: bool
    stdp_gate: StdpGate
    #: The BrainParams JSON exactly as given (hashed by `digest`).
    raw: dict[str, Any] = field(repr=False)
    #: MODEL.md §4 (never `team`: see `NOT_IMPLEMENTED`).
    adaptation_rule: AdaptationRule
    #: MODEL.md §4.
    inactivation: Inactivation
    #: MODEL.md §3.
    exploration: Exploration
    scan_steps: int
    scan_wander_steps: int

    def __getattr__(self, name: str) -> float:
        try:
            value: float = self.__dict__["values"][name]
            return value
        except KeyError:
            raise AttributeError(name) from None

    @property
    def steps_per_window(self) -> int:
        return round(self.values["window_ms"] / self.values["dt_ms"])

    @property
    def steps_per_sample(self) -> int:
        return round(self.values["trace_dt_ms"] / self.values["dt_ms"])


def _err(name: str, message: str) -> BrainConfigError:
    return BrainConfigError(f"brain.{name}: {message}")


def pretrained_weights_path() -> Path:
    """Where the checked-in pre-trained CS weights are read from: `$SWARMSTEP_PRETRAINED_WEIGHTS`,
    else the package's own `data/pretrained_weights.json`, else the repository's
    `client-sdk/data/pretrained_weights.json` (a source checkout or an editable install)."""
    env = os.environ.get("SWARMSTEP_PRETRAINED_WEIGHTS")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    for p in (
        here.parent / "data" / "pretrained_weights.json",
        here.parents[2] / "data" / "pretrained_weights.json",
    ):
        if p.is_file():
            return p
    raise BrainConfigError(
        "brain.cs_weights: 'pretrained' needs the checked-in weights "
        "(client-sdk/data/pretrained_weights.json), which are not installed with this package; "
        "set SWARMSTEP_PRETRAINED_WEIGHTS to that file or give explicit weights "
        '({"explicit": {"to_visln": [...], "to_visrn": [...]}})'
    )


def _bits(hexes: Sequence[str]) -> tuple[float, float, float]:
    xs = [struct.unpack("<d", int(h, 16).to_bytes(8, "little"))[0] for h in hexes]
    if len(xs) != 3:
        raise BrainConfigError("pre-trained weights: expected three per interneuron")
    return xs[0], xs[1], xs[2]


def parse_params(brain: Any) -> Params:
    """Check the setup's `brain` (BrainParams JSON) and resolve its CS weights. Refuses, naming
    the field, anything these brains do not implement: an unknown field (a parameter added to
    the Rust brain after this package's models were generated), one of no kind these brains
    handle (`UNHANDLED_FIELDS`), a missing one, a value of another kind, a choice they do not
    implement."""
    if not isinstance(brain, dict):
        raise BrainConfigError("setup.brain: expected the BrainParams object")
    known = set(FIELDS)
    for k in brain:
        if k not in known or k in UNHANDLED_FIELDS:
            raise _err(
                k,
                "this brain does not implement this parameter (it knows the "
                "BrainParams of the server its package was generated from, "
                "swarmstep.models; refusing rather than ignoring it)",
            )
    for k in FIELDS:
        if k not in brain:
            raise _err(k, "missing (the setup carries every BrainParams field)")
    values: dict[str, float] = {}
    for k in NUMERIC_FIELDS:
        x = brain[k]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise _err(k, f"must be a finite number, got {x!r}")
        values[k] = float(x)
    ints: dict[str, int] = {}
    for k in INTEGER_FIELDS:
        x = brain[k]
        if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < 1 << 32:
            raise _err(k, f"must be a whole number in [0, 2^32), got {x!r}")
        ints[k] = x
    if not isinstance(brain["stdp_enabled"], bool):
        raise _err("stdp_enabled", f"must be true or false, got {brain['stdp_enabled']!r}")
    for k, choices in CHOICE_FIELDS.items():
        if brain[k] not in choices:
            raise _err(k, f"{brain[k]!r} is not one of {choices}")
    gate = brain["stdp_gate"]
    v = values
    for k in (
        "dt_ms",
        "window_ms",
        "trace_dt_ms",
        "tau_syn_ms",
        "tau_syn_inh_ms",
        "stdp_tau_plus_ms",
        "stdp_tau_minus_ms",
        "izh_a",
        "wheel_max_speed",
    ):
        if v[k] <= 0:
            raise _err(k, f"must be > 0, got {v[k]}")
    for k, step in (("window_ms", v["dt_ms"]), ("trace_dt_ms", v["dt_ms"])):
        n = round(v[k] / step)
        if n < 1 or abs(n * step - v[k]) > 1e-9 * v[k]:
            raise _err(k, f"{v[k]} is not a whole multiple of dt_ms = {step}")
    if round(v["window_ms"] / v["dt_ms"]) % round(v["trace_dt_ms"] / v["dt_ms"]):
        raise _err("trace_dt_ms", f"{v['trace_dt_ms']} does not divide window_ms")
    if not 0.0 <= v["tan_decay"] <= 1.0:
        raise _err("tan_decay", f"must lie in [0, 1], got {v['tan_decay']}")
    if v["bias_min"] > v["bias_max"]:
        raise _err("bias_min", "bounds inverted")
    if ints["scan_steps"] == 0:
        raise _err("scan_steps", "must be at least 1 (a scan of no steps is wander)")
    if not 0.0 < v["scan_speed"] <= v["wheel_max_speed"]:
        raise _err("scan_speed", f"must lie in (0, wheel_max_speed], got {v['scan_speed']}")
    cs = brain["cs_weights"]
    if cs == "pretrained":
        path = pretrained_weights_path()
        data = json.loads(path.read_text())
        to_l, to_r = _bits(data["to_visln_bits"]), _bits(data["to_visrn_bits"])
    elif cs == "naive":
        to_l = to_r = (v["cs_w_naive"], v["cs_w_naive"], v["cs_w_naive"])
    elif isinstance(cs, dict) and set(cs) == {"explicit"} and isinstance(cs["explicit"], dict):
        ex = cs["explicit"]
        if set(ex) != {"to_visln", "to_visrn"}:
            raise _err("cs_weights.explicit", "needs exactly to_visln and to_visrn")
        ws = []
        for name in ("to_visln", "to_visrn"):
            w = ex[name]
            if not isinstance(w, list) or len(w) != 3:
                raise _err(f"cs_weights.explicit.{name}", "needs three weights [V0, V1, V2]")
            for j, x in enumerate(w):
                if (
                    isinstance(x, bool)
                    or not isinstance(x, (int, float))
                    or not (0.0 <= x <= v["cs_w_max"])
                ):
                    raise _err(
                        f"cs_weights.explicit.{name}[{j}]",
                        f"must lie in [0, cs_w_max = {v['cs_w_max']}], got {x!r}",
                    )
            ws.append(tuple(float(x) for x in w))
        to_l, to_r = ws[0], ws[1]  # type: ignore[assignment]
    else:
        raise _err(
            "cs_weights",
            f"{cs!r} is not implemented here ('pretrained', 'naive' or {{'explicit': ...}})",
        )
    return Params(
        values,
        to_l,
        to_r,
        brain["stdp_enabled"],
        gate,
        dict(brain),
        adaptation_rule=brain["adaptation_rule"],
        inactivation=brain["inactivation"],
        exploration=brain["exploration"],
        scan_steps=ints["scan_steps"],
        scan_wander_steps=ints["scan_wander_steps"],
    )


# ---------------------------------------------------------------------------------------------
# The JSON text serde writes of them
# ---------------------------------------------------------------------------------------------


def rust_f64(x: float) -> str:
    """`x` as serde_json writes an f64 (ryu's shortest form: `20.0`, `0.00001`, `1e-9`,
    `1.5e16`)."""
    if x == 0.0:
        return "-0.0" if math.copysign(1.0, x) < 0 else "0.0"
    sign = "-" if x < 0 else ""
    mant, _, e = repr(abs(x)).partition("e")
    whole, _, frac = mant.partition(".")
    digits = (whole + frac).lstrip("0")
    point = len(whole) + int(e or 0) - (len(whole + frac) - len((whole + frac).lstrip("0")))
    digits = digits.rstrip("0") or "0"
    n = len(digits)
    if point - n >= 0 and point <= 16:
        return f"{sign}{digits}{'0' * (point - n)}.0"
    if 0 < point <= 16:
        return f"{sign}{digits[:point]}.{digits[point:]}"
    if -5 < point <= 0:
        return f"{sign}0.{'0' * -point}{digits}"
    tail = f".{digits[1:]}" if n > 1 else ""
    return f"{sign}{digits[0]}{tail}e{point - 1}"


def _rust_json(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return rust_f64(x)
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, list):
        return "[" + ",".join(_rust_json(y) for y in x) + "]"
    if isinstance(x, dict):
        return "{" + ",".join(f"{json.dumps(k)}:{_rust_json(v)}" for k, v in x.items()) + "}"
    raise TypeError(f"not JSON: {x!r}")


def reference_json(brain: dict[str, Any]) -> str:
    """The BrainParams JSON text exactly as the Rust brain's serde writes it (compact, fields
    in `FIELDS` order, floats in ryu's form): what its state digest hashes. The JSON numbers of
    f64 fields are written as floats (`20` given is `20.0`), of the u32 ones as integers."""
    out = []
    for k in FIELDS:
        x = brain[k]
        if k in NUMERIC_FIELDS:
            x = float(x)
        elif k == "cs_weights" and isinstance(x, dict):
            ex = x["explicit"]
            x = {"explicit": {n: [float(w) for w in ex[n]] for n in ("to_visln", "to_visrn")}}
        out.append(f"{json.dumps(k)}:{_rust_json(x)}")
    return "{" + ",".join(out) + "}"
