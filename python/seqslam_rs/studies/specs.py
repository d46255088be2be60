"""The small specification languages of the studies: frame sizes, ``--set`` overrides,
``compare`` configurations and effect chains."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from ..camera import DarkCamera, LongExposure
from ..config import parse_set
from ..errors import UsageError
from ..params import PRESETS, Params

# ---------------------------------------------------------------------------------------
# Parsing of the small specification languages
# ---------------------------------------------------------------------------------------


#: The type of every :class:`Params` field, by name (``n_threads``: int, its default None).
FIELD_TYPES = {f.name: type(getattr(Params(), f.name)) for f in fields(Params)}
FIELD_TYPES["n_threads"] = int


def field_value(name: str, text: Any) -> Any:
    """The value of the :class:`Params` field ``name`` given as ``text`` (``--set``, a sweep
    value), converted to the field's int or float; a non-string is kept as it is."""
    if name not in FIELD_TYPES:
        raise UsageError(f"{name}: unknown parameter; expected one of {sorted(FIELD_TYPES)}")
    if not isinstance(text, str):
        return text
    kind = FIELD_TYPES[name]
    try:
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
    except ValueError:
        raise UsageError(f"{name}: expected {kind.__name__}, got {text!r}") from None
    return text


def parse_overrides(items: Sequence[str] | Mapping[str, Any] | None) -> dict[str, Any]:
    """``["ds=20", "vmax=1.5"]`` (``--set``, parsed by :func:`seqslam_rs.config.parse_set`)
    or a mapping -> ``{"ds": 20, "vmax": 1.5}``, typed like the :class:`Params` fields."""
    if items is None:
        return {}
    pairs = items.items() if isinstance(items, Mapping) else (parse_set(item) for item in items)
    return {k: field_value(k, v) for k, v in pairs}


def preset_params(preset: str, overrides: Mapping[str, Any]) -> Params:
    """The preset ``preset`` with ``overrides``; an invalid value is a UsageError."""
    try:
        return Params.preset(preset, **overrides)
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from None


def parse_variant(spec: str | Params, label: str | None = None) -> tuple[str, Params, str]:
    """A variant of the ``compare`` study (``--variant``): ``"[LABEL=]PRESET[,KEY=VALUE...]"``
    (e.g. ``"long=paper,ds=20"``) or a :class:`Params` -> ``(label, params, spec)``."""
    if isinstance(spec, Params):
        diff = {k: v for k, v in spec.to_dict().items() if getattr(PRESETS["paper"], k, None) != v}
        text = ",".join(["paper"] + [f"{k}={v}" for k, v in diff.items()])
        return (label or text), spec, text
    text = spec.strip()
    head, _, _ = text.partition(",")
    if "=" in head:
        lab, text = text.split("=", 1)
        label = label or lab.strip()
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise UsageError(f"variant: empty specification {spec!r}")
    preset, rest = parts[0], parts[1:]
    if preset not in PRESETS:
        raise UsageError(f"variant {spec!r}: unknown preset {preset!r}; expected one of {sorted(PRESETS)}")
    params = preset_params(preset, parse_overrides(rest))
    return (label or text), params, text


@dataclass(frozen=True)
class Chain:
    """A parsed effect chain: an optional source override and ``(kind, options)`` effects."""

    source: str | None = None
    effects: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    spec: str = "real"

    @property
    def real(self) -> bool:
        return not self.effects


_DARK_KEYS = {"exposure", "gain", "read_noise", "full_well", "headlight", "seed"}
_LONG_KEYS = {"ms", "period_ms", "fps", "k", "period"}


def parse_chain(spec: str) -> Chain:
    """Parses an effect chain such as ``"src:winter+long:ms=1000+dark:exposure=0.25,gain=1"``
    (see the module docstring); ``"real"`` or ``""`` is no effect."""
    text = (spec or "real").strip()
    if text in ("real", ""):
        return Chain(spec="real")
    source = None
    effects = []
    for part in text.split("+"):
        part = part.strip()
        kind, _, rest = part.partition(":")
        kind = kind.strip().lower()
        if kind == "real":
            continue
        if kind == "src":
            if not rest:
                raise UsageError(f"chain {spec!r}: 'src:' needs a path")
            source = rest.strip()
            continue
        if kind not in ("long", "dark"):
            raise UsageError(
                f"chain {spec!r}: unknown element {part!r}; expected real, src:PATH, long:... or dark:..."
            )
        opts: dict[str, float] = {}
        for kv in filter(None, (x.strip() for x in rest.split(","))):
            if "=" not in kv:
                raise UsageError(f"chain {spec!r}: expected KEY=VALUE in {part!r}, got {kv!r}")
            k, v = (x.strip() for x in kv.split("=", 1))
            allowed = _LONG_KEYS if kind == "long" else _DARK_KEYS
            if k not in allowed:
                raise UsageError(f"chain {spec!r}: {kind} has no option {k!r}; expected {sorted(allowed)}")
            try:
                opts[k] = float(v)
            except ValueError:
                raise UsageError(f"chain {spec!r}: {k}={v!r} is not a number") from None
        if kind == "long" and ("ms" in opts) == ("k" in opts):
            raise UsageError(f"chain {spec!r}: long needs exactly one of ms=... or k=...")
        effects.append((kind, tuple(opts.items())))
    return Chain(source=source, effects=tuple(effects), spec=text)


def build_effects(chain: Chain, fps: float | None) -> tuple[list[Any], float]:
    """The effect objects of ``chain`` (``fps``: the source video's frame rate, for
    ``long:ms=``) and their content shift ``sum (k - 1) / 2``, source frames."""
    objs: list[Any] = []
    shift = 0.0
    for kind, items in chain.effects:
        o = dict(items)
        try:
            if kind == "long":
                if "k" in o:
                    le = LongExposure(int(o["k"]), int(o.get("period", 1)))
                else:
                    f = o.get("fps", fps)
                    if f is None:
                        raise UsageError(
                            f"chain {chain.spec!r}: long:ms=... needs fps=... for a source "
                            "that is not a video"
                        )
                    le = LongExposure.from_ms(o["ms"], f, o.get("period_ms"))
                objs.append(le)
                shift += (le.k - 1) / 2.0
            else:
                kw: dict[str, Any] = {k: v for k, v in o.items() if k not in ("headlight", "seed")}
                kw["headlight"] = bool(o.get("headlight", 0))
                kw["seed"] = int(o.get("seed", 0))
                objs.append(DarkCamera(**kw))
        except UsageError:
            raise
        except (ValueError, TypeError) as exc:
            raise UsageError(f"chain {chain.spec!r}: {exc}") from None
    return objs, shift
