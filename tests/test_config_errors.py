"""Configuration errors a person can act on: every error names the file, the ``section.key``, what was given and
what is allowed; no value is silently coerced, and no value gives a traceback (an exception other than the
loader's ConfigError). The known cases first, as tried as a new user would, then every key of every section fed
values of the wrong type."""

from __future__ import annotations

import math
import typing
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pvtol_mav.config import ConfigError, load_config, schema
from pvtol_mav.errors import PvtolError

ROOT = Path(__file__).resolve().parents[1]


def _toml(value: Any) -> str:
    """A value in TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else "nan" if value != value else "inf" if value > 0 else "-inf"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + "".join(f"\\u{ord(ch):04x}" if ord(ch) < 0x20 or ch in '"\\\x7f' else ch for ch in value) + '"'
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    return "[" + ", ".join(_toml(v) for v in value) + "]"


def _load(tmp_path: Path, text: str) -> Any:
    f = tmp_path / "flight.toml"
    f.write_text(text)
    return load_config(f)


def _refused(tmp_path: Path, text: str) -> str:
    with pytest.raises(ConfigError) as info:
        _load(tmp_path, text)
    msg = str(info.value)
    assert str(tmp_path / "flight.toml") in msg
    return msg


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ('[link]\nsysid = "one"\n', ["link.sysid", "an integer", '"one"']),
        ('[gains]\na = "2"\n', ["gains.a", "a finite number", '"2"']),
        ("[gains]\na = true\n", ["gains.a", "a finite number", "true"]),
        ("[gains]\na = 1e308\nb = 1e308\nc = 1e308\nd = 1e308\n", ["gains.a", "(0, 1e6]", "1e+308"]),
        ("[gains]\nc = 1e300\n", ["gains.c", "(0, 1e6]"]),
        ("[gains]\ndesign_c = 1e308\n", ["gains.design_c", "(0, 1]"]),
        ("[gains]\ndelta = inf\n", ["gains.delta", "a finite number", "inf"]),
        ("[control]\nperiod_s = nan\n", ["control.period_s", "a finite number", "nan"]),
        ("[link]\nsysid = 1.0\n", ["link.sysid", "an integer", "1.0"]),
        ("[takeoff]\nrelifts = 1.5\n", ["takeoff.relifts", "an integer"]),
        ("[mission]\nautostart = 1\n", ["mission.autostart", "true or false", "1"]),
        ("[mission]\ntrajectory = 3\n", ["mission.trajectory", "a string", "3"]),
        ('[mission]\nwaypoints = [[0, "x"]]\n', ["mission.waypoints", "a list of [finite number, finite number]"]),
        ("[serve]\ngcs_sysids = 255\n", ["serve.gcs_sysids", "a list of integers", "255"]),
        ("[serve]\ngcs_sysids = [true]\n", ["serve.gcs_sysids", "a list of integers"]),
        ("[vehicle]\nhover_thrust = true\n", ["vehicle.hover_thrust", "a finite number or a string", "true"]),
        ("[vehicle]\ntilt_max_deg = 95\n", ["vehicle.tilt_max_deg", "(0, 90)", "95"]),
        ("[vehicle]\nthrust_min = 0.5\nthrust_max = 0.4\n", ["vehicle.thrust_min", "vehicle.thrust_max"]),
        ("[vehicle]\ninner_att_p = 0\n", ["vehicle.inner_att_p", "[0.1, 1000]"]),
        ("[link]\ntime_scale = 0\n", ["link.time_scale", "[0.1, 1000]"]),
        ("[link]\ncompid = 256\n", ["link.compid", "1..255", "256"]),
        ('[link]\nconnect = "tcp://256.1.1.1:5760"\n', ["link.connect", "256 is not a valid IPv4 octet"]),
        ('[link]\nconnect = "bluetooth"\n', ["link.connect", "bad connection URL"]),
        ("[link]\nsysd = 3\n", ["unknown key link.sysd", "did you mean link.sysid?", "sysid, compid"]),
        ("[mision]\n", ["unknown section [mision]", "did you mean [mission]?"]),
        ("link = 3\n", ["[link] must be a table", "link = 3"]),
        ("[gains]\ndesign_c = 0.13\na = 3\n", ["gains.design_c", "gains.a"]),
    ],
)
def test_known_cases_name_file_key_given_and_allowed(tmp_path: Path, text: str, names: list[str]) -> None:
    msg = _refused(tmp_path, text)
    for n in names:
        assert n in msg, f"{n!r} not in {msg!r}"


def test_a_binary_file_is_named(tmp_path: Path) -> None:
    f = tmp_path / "flight.toml"
    f.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(ConfigError, match=r"flight\.toml: not a TOML file: byte 0x89 at offset 0 .*not UTF-8"):
        load_config(f)


def test_a_directory_and_a_missing_file_are_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cannot read configuration .*missing\.toml: No such file"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="cannot read configuration"):
        load_config(tmp_path)


def test_integers_where_numbers_are_wanted_still_load(tmp_path: Path) -> None:
    c = _load(tmp_path, "[gains]\na = 3\nb = 1\nc = 0.5\nd = 0.25\n[mission]\nhover_s = 5\nwaypoints = [[0, 1]]\n")
    assert c.flight.control.gains.a == 3.0 and c.flight.mission.hover_s == 5.0
    assert c.flight.mission.waypoints == ((0.0, 1.0),)


def test_the_examples_still_load() -> None:
    for f in sorted((ROOT / "examples").glob("*.toml")):
        load_config(f)


def test_the_schema_covers_every_key_the_examples_use() -> None:
    import tomllib

    keys = schema()
    for f in sorted((ROOT / "examples").glob("*.toml")):
        for sec, values in tomllib.loads(f.read_text()).items():
            assert set(values) <= set(keys[sec]), f.name


# ---- every key of every section, values of the wrong type ------------------------------------------------------

_KEYS = [(sec, key, hint) for sec, hints in schema().items() for key, hint in hints.items()]
_TEXT = st.text(max_size=12)
_TABLE = st.dictionaries(st.sampled_from(["x", "a", "key"]), st.integers(-5, 5), min_size=0, max_size=2)
_LIST = st.lists(st.one_of(st.integers(-5, 5), _TEXT), max_size=3)
_NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])
_INT64 = st.integers(-(2**63), 2**63 - 1)


def _arms(hint: Any) -> list[Any]:
    return [a for a in typing.get_args(hint) if a is not type(None)] if typing.get_args(hint) and \
        typing.get_origin(hint) is not tuple else [hint]  # fmt: skip


def _wrong(hint: Any) -> st.SearchStrategy[Any]:
    """Values that are of none of the types ``hint`` allows."""
    arms = _arms(hint)
    choices: list[st.SearchStrategy[Any]] = [_TABLE]
    if str not in arms:
        choices.append(_TEXT)
    if bool not in arms:
        choices.append(st.booleans())
    if not ({int, float} & set(arms)):
        choices += [_INT64, st.floats(allow_nan=True, allow_infinity=True)]
    if float not in arms:
        choices.append(st.floats(allow_nan=False, allow_infinity=False).filter(lambda v: not v.is_integer()))
    choices.append(_NONFINITE)  # never a finite number, nor a string
    if typing.get_origin(hint) is not tuple:
        choices.append(_LIST)
    else:
        choices.append(st.lists(st.one_of(_TEXT, st.booleans(), _TABLE), min_size=1, max_size=3))
    return st.one_of(choices)


def _edge(hint: Any) -> st.SearchStrategy[Any]:
    """Values of the right type at the edges: huge, tiny, negative, empty."""
    arms = _arms(hint)
    choices: list[st.SearchStrategy[Any]] = []
    if float in arms:
        choices.append(st.sampled_from([1e308, -1e308, 1.7976931348623157e308, 5e-324, -1.0, -0.0, 0.0, 1e-300]))
        choices.append(st.floats(allow_nan=False, allow_infinity=False))
    if int in arms or float in arms:
        choices.append(st.sampled_from([-(2**63), 2**63 - 1, -1, 0]))
    if str in arms:
        choices.append(st.sampled_from(["", " ", "\u00e9\u00e9", "x" * 500]))
    if typing.get_origin(hint) is tuple:
        choices.append(st.just([]))
        pair = st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=2, max_size=2)
        choices.append(st.lists(pair if typing.get_origin(typing.get_args(hint)[0]) is tuple else _INT64, max_size=3))
    if bool in arms:
        choices.append(st.booleans())
    return st.one_of(choices) if choices else st.nothing()


def _feed(tmp_path: Path, data: st.DataObject, values: Any, refused: bool) -> None:
    """One key of one section given a value drawn from ``values(hint)``: refused (``refused``: always) by a
    ConfigError naming the file and the ``section.key``, never by another exception."""
    sec, key, hint = data.draw(st.sampled_from(_KEYS), label="key")
    value = data.draw(values(hint), label="value")
    f = tmp_path / "flight.toml"
    f.write_text(f"[{sec}]\n{key} = {_toml(value)}\n")
    try:
        load_config(f)
    except Exception as exc:  # the point: nothing but ConfigError
        assert isinstance(exc, ConfigError) and isinstance(exc, PvtolError), repr(exc)
        assert str(f) in str(exc) and f"{sec}.{key}" in str(exc), str(exc)
    else:
        assert not refused, f"{sec}.{key} = {_toml(value)} was taken"


_FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@_FUZZ
@given(data=st.data())
def test_every_key_refuses_values_of_the_wrong_type(tmp_path: Path, data: st.DataObject) -> None:
    _feed(tmp_path, data, _wrong, refused=True)


@_FUZZ
@given(data=st.data())
def test_every_key_takes_or_names_edge_values(tmp_path: Path, data: st.DataObject) -> None:
    _feed(tmp_path, data, _edge, refused=False)


# ---- connection URLs: a reason that is never empty ----------------------------------------------------------------


@pytest.mark.parametrize("url", ["tcp://256.1.1.1:5760", "udpin://10.0.0.300:14540", "udpout:1.2.3.999:14550"])
def test_an_address_that_is_not_ipv4_is_refused_with_the_octet(url: str) -> None:
    from pvtol_mav.link.urls import LinkUrlError, parse_url

    with pytest.raises(LinkUrlError, match=r"(256|300|999) is not a valid IPv4 octet \(0\.\.255\)"):
        parse_url(url)


def test_hostnames_and_good_addresses_still_parse() -> None:
    from pvtol_mav.link.urls import parse_url

    assert parse_url("tcp://255.255.255.255:5760").host == "255.255.255.255"
    assert parse_url("tcp://localhost:5760").host == "localhost"
    assert parse_url("tcp://drone.local:5760").host == "drone.local"


def test_a_link_that_does_not_open_says_why() -> None:
    from pvtol_mav.link.connection import _reason

    assert "no connection within 2.5 s" in _reason(TimeoutError(), 2.5)
    assert _reason(ConnectionRefusedError(111, "Connection refused"), 1.0).endswith("Connection refused")
    e = OSError()
    e.errno = 113
    assert _reason(e, 1.0) == __import__("os").strerror(113)
    assert _reason(OSError(), 1.0) == "OSError"
