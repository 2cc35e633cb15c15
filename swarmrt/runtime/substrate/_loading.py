"""Profiles from files: the builtin ones and profile YAML files, the command line's overrides, a summary."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from types import MappingProxyType

from swarmrt.core.errors import SpecError, UsageError
from swarmrt.core.spec import Spec
from swarmrt.core.yamlsafe import Document
from swarmrt.runtime.substrate._profile import _IR_FIELDS, _WIFI_FIELDS, IrLink, Profile, WifiLink, _problem

__all__ = ["BUILTIN_PROFILES", "builtin_profile_path", "describe", "load_profile"]

BUILTIN_PROFILES = ("simulation", "physical")

_PROFILE_KEYS = ("name", "substrate", "link", "timing", "speed")
_LINKS: dict[str, tuple[type[IrLink] | type[WifiLink], dict[str, str], str]] = {
    "simulation": (IrLink, _IR_FIELDS, "IR"),
    "physical": (WifiLink, _WIFI_FIELDS, "WiFi"),
}


def builtin_profile_path(name: str) -> Path:
    """Where the builtin profile ``name`` lives: ``swarmrt/runtime/profiles/<name>.yaml``."""
    return Path(str(resources.files("swarmrt.runtime") / "profiles" / f"{name}.yaml"))


def _pairs(spec: Spec) -> set[tuple[str, str]]:
    return {(t.src, t.dst) for t in spec.transitions}


def _row_key(key: str, spec: Spec) -> tuple[str | None, str]:
    """(normalised "from->to", "") or (None, why not)."""
    parts = key.split("->")
    if len(parts) != 2:
        return None, f'expected a transition "from->to", found {key!r}'
    src, dst = (p.strip() for p in parts)
    if (src, dst) not in _pairs(spec):
        known = ", ".join(sorted({f"{t.src}->{t.dst}" for t in spec.transitions}))
        return None, f"unknown transition {key!r}: spec {spec.name!r} has no transition from {src!r} to {dst!r} " + (
            f"(transitions: {known})"
        )
    return f"{src}->{dst}", ""


def load_profile(name_or_path: str, spec: Spec, overrides: Sequence[str] = ()) -> Profile:
    """The profile ``simulation``, ``physical`` or the one in the YAML file at ``name_or_path``, with ``overrides``.

    The spec's ``timing[<substrate>]`` rows are the base, the file's ``timing`` rows override them, and
    ``overrides`` (``key=value``: a link field, ``speed`` or ``timing.from->to=mean,delta``) override both.
    Raises :class:`SpecError` for a bad file and :class:`UsageError` for a bad override.
    """
    builtin = name_or_path in BUILTIN_PROFILES
    path = builtin_profile_path(name_or_path) if builtin else Path(name_or_path)
    file = str(path)
    if not builtin and not _exists(path) and len(path.parts) == 1 and path.suffix not in (".yaml", ".yml"):
        raise UsageError(
            f"unknown profile {name_or_path!r}: expected {' or '.join(BUILTIN_PROFILES)}, or a profile YAML file"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("no such profile file", file=file) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the profile: {exc}", file=file) from None
    profile = _parse_profile(Document(text, file), spec, default_name=name_or_path if builtin else path.stem)
    return _apply_overrides(profile, spec, overrides)


def _exists(path: Path) -> bool:
    """``path.exists()``, False for a name the file system refuses (too long): the read then says why."""
    try:
        return path.exists()
    except OSError:
        return False


def _parse_profile(doc: Document, spec: Spec, default_name: str) -> Profile:
    raw = doc.value
    if not isinstance(raw, dict):
        raise doc.error("", f"expected a mapping with keys {', '.join(_PROFILE_KEYS)}, found {raw!r}")
    for key in raw:
        if key not in _PROFILE_KEYS:
            raise doc.error(str(key), f"unknown key {key!r} (known: {', '.join(_PROFILE_KEYS)})")
    if "substrate" not in raw:
        raise doc.error("", f"missing key 'substrate' (expected {' or '.join(BUILTIN_PROFILES)})")
    substrate = raw["substrate"]
    if substrate not in _LINKS:
        raise doc.error("substrate", f"unknown substrate {substrate!r} (expected {' or '.join(BUILTIN_PROFILES)})")
    cls, fields, kind = _LINKS[substrate]

    name = raw.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise doc.error("name", f"expected a non-empty string, found {name!r}")

    raw_link = raw.get("link")
    raw_link = {} if raw_link is None else raw_link
    if not isinstance(raw_link, dict):
        raise doc.error("link", f"expected a mapping of {kind} link fields, found {raw_link!r}")
    values: dict[str, float] = {}
    for key, value in raw_link.items():
        kpath = f"link.{key}"
        if key not in fields:
            raise doc.error(kpath, _unknown_field(str(key), substrate))
        why = _problem(fields[key], value)
        if why is not None:
            raise doc.error(kpath, why)
        values[key] = float(value)
    try:
        link = cls(**values)
    except UsageError as exc:
        raise doc.error("link", str(exc)) from None

    speed = raw.get("speed", 1.0)
    why = _problem("pos", speed)
    if why is not None:
        raise doc.error("speed", why)

    timing = dict(spec.timing.get(substrate, {}))
    raw_timing = raw.get("timing")
    raw_timing = {} if raw_timing is None else raw_timing
    if not isinstance(raw_timing, dict):
        raise doc.error("timing", f'expected a mapping of "from->to" to [mean_ms, delta_ms], found {raw_timing!r}')
    for key, value in raw_timing.items():
        kpath = f"timing.{key}"
        norm, why = _row_key(str(key), spec)
        if norm is None:
            raise doc.error(kpath, why)
        if not (isinstance(value, list) and len(value) == 2):
            raise doc.error(kpath, f"expected [mean_ms, delta_ms], found {value!r}")
        for j, v in enumerate(value):
            why2 = _problem("nonneg", v)
            if why2 is not None:
                raise doc.error(f"{kpath}[{j}]", why2)
        timing[norm] = (float(value[0]), float(value[1]))
    return Profile(name=name, link=link, timing=MappingProxyType(timing), speed=float(speed))


def _unknown_field(key: str, substrate: str) -> str:
    _, fields, kind = _LINKS[substrate]
    msg = f"unknown {kind} link field {key!r} (known: {', '.join(fields)})"
    for other, (_, other_fields, other_kind) in _LINKS.items():
        if other != substrate and key in other_fields:
            msg += f"; {key!r} belongs to the {other} ({other_kind}) link"
    return msg


def _number(flag: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"override {flag!r}: expected a number, found {text!r}") from None


def _apply_overrides(profile: Profile, spec: Spec, overrides: Sequence[str]) -> Profile:
    if not overrides:
        return profile
    substrate = profile.substrate
    cls, fields, _ = _LINKS[substrate]
    link_values: dict[str, float] = {}
    timing = dict(profile.timing)
    speed = profile.speed
    hint = "e.g. loss=0.1, speed=2 or timing.detection->idle=100,5"
    for flag in overrides:
        key, sep, text = flag.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key or not text:
            raise UsageError(f"override {flag!r}: expected key=value, {hint}")
        if key == "speed":
            speed = _number(flag, text)
            why = _problem("pos", speed)
            if why is not None:
                raise UsageError(f"override {flag!r}: speed: {why}")
        elif key.startswith("timing."):
            norm, why = _row_key(key[len("timing.") :], spec)
            if norm is None:
                raise UsageError(f"override {flag!r}: {why}")
            parts = text.split(",")
            if len(parts) != 2:
                raise UsageError(f"override {flag!r}: expected mean_ms,delta_ms such as 100,5, found {text!r}")
            row = (_number(flag, parts[0].strip()), _number(flag, parts[1].strip()))
            for v in row:
                why = _problem("nonneg", v)
                if why is not None:
                    raise UsageError(f"override {flag!r}: {why}")
            timing[norm] = row
        elif key in fields:
            value = _number(flag, text)
            why = _problem(fields[key], value)
            if why is not None:
                raise UsageError(f"override {flag!r}: {key}: {why}")
            link_values[key] = value
        else:
            raise UsageError(
                f"override {flag!r}: {_unknown_field(key, substrate)}, or speed, or timing.from->to (for {hint})"
            )
    try:
        link = cls(**{**dataclasses.asdict(profile.link), **link_values})
    except UsageError as exc:
        raise UsageError(f"overrides {', '.join(map(repr, overrides))}: {exc}") from None
    return Profile(name=profile.name, link=link, timing=MappingProxyType(timing), speed=speed)


def _ms(seconds: float) -> str:
    return f"{seconds * 1000:g} ms"


def describe(profile: Profile) -> str:
    """A one-line human summary of ``profile``."""
    link = profile.link
    if isinstance(link, IrLink):
        bursts = (
            f"GE bursts {link.burst_loss_rate:.1%} (mean {1 / link.ge_p_bad_good:g} msgs)"
            if link.burst_loss_rate > 0 and link.ge_p_bad_good > 0
            else ("GE bursts stuck bad" if link.burst_loss_rate > 0 else "no bursts")
        )
        what = (
            f"IR link: range {link.range_m:g} m, cone {link.cone_deg:g} deg, {link.baud:g} baud, "
            f"base {_ms(link.base_latency_s)}, loss {link.loss:.1%}, {bursts}"
        )
    else:
        tail = (
            f"tail {link.tail_prob:.1%} Pareto({_ms(link.tail_scale_s)}, alpha {link.tail_alpha:g})"
            if link.tail_prob > 0
            else "no tail"
        )
        stalls = (
            f"stalls {link.stall_rate_hz:g}/s for {_ms(link.stall_s)}"
            if link.stall_rate_hz > 0 and link.stall_s > 0
            else "no stalls"
        )
        what = f"WiFi link: latency {_ms(link.latency_s)} +/- {_ms(link.jitter_s)}, {tail}, {stalls}, no loss"
    rows = len(profile.timing)
    return f"{profile.name} ({what}); {rows} timing row{'s' if rows != 1 else ''}; speed x{profile.speed:g}"
