"""A user's .sumocfg read as SUMO reads it (sumo/sumocfg.read_sumocfg): every syntax SUMO
accepts for an option (value, v, the element's text, synonyms, options outside a
section), held against SUMO's own reading of the same file (``sumo -c FILE
--save-configuration OUT`` writes what it read in canonical form, without simulating)."""

from __future__ import annotations

import subprocess
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sumo_formation.sumo.session import sumo_binary
from sumo_formation.sumo.sumocfg import read_sumocfg

pytestmark = pytest.mark.sumo

#: (section, long name, synonym or None, a value SUMO takes)
OPTIONS = (("time", "begin", "b", "7"), ("time", "end", "e", "99"),
           ("time", "step-length", None, "0.5"), ("random_number", "seed", None, "5"),
           ("traci_server", "remote-port", None, "47811"),
           ("output", "output-prefix", None, "x_"))


def sumo_reads(path: Path) -> dict[str, str] | None:
    """The options SUMO reads from a configuration (None: SUMO refuses it)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "resolved.sumocfg"
        proc = subprocess.run([str(sumo_binary()), "-c", str(path), "--save-configuration",
                               str(out)], capture_output=True, text=True, timeout=60)
        if proc.returncode != 0:
            return None
        root = ET.parse(out).getroot()
        return {el.tag: el.get("value") for el in root.iter()
                if el is not root and not len(el) and el.get("value") is not None}


def form(name: str, value: str, how: str) -> str:
    if how == "value":
        return f'<{name} value="{value}"/>'
    if how == "v":
        return f'<{name} v="{value}"/>'
    if how == "empty-value-v":
        return f'<{name} value="" v="{value}"/>'
    if how == "text":
        return f"<{name}>{value}</{name}>"
    if how == "text-lines":
        return f"<{name}>\n  {value}\n</{name}>"
    if how == "empty-v-text":
        return f'<{name} v="">{value}</{name}>'
    if how == "twice-in-one":  # value and v: SUMO refuses the file
        return f'<{name} value="{value}" v="{value}"/>'
    raise AssertionError(how)


HOWS = ("value", "v", "empty-value-v", "text", "text-lines", "empty-v-text", "twice-in-one")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(OPTIONS), st.sampled_from(HOWS), st.booleans(),
                          st.booleans()), min_size=1, max_size=5))
def test_the_package_reads_a_configuration_as_sumo_does(picks):
    by_section: dict[str, list[str]] = {}
    loose = []
    for (section, name, synonym, value), how, use_synonym, outside in picks:
        tag = synonym if (use_synonym and synonym) else name
        (loose if outside else by_section.setdefault(section, [])).append(form(tag, value, how))
    body = "".join(f"<{s}>{''.join(items)}</{s}>" for s, items in by_section.items())
    # text over several lines reaches SUMO's parser in pieces that it may not take (an
    # integer option then keeps its default): there the package's reading may see an
    # option SUMO leaves unset (stricter, never laxer)
    lines = {(name if not (use and syn) else syn) for (_, name, syn, _), how, use, _ in picks
             if how == "text-lines"}
    lines = {n for (_, n, syn, _), *_ in picks if n in lines or syn in lines}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "user.sumocfg"
        path.write_text(f"<configuration>{body}{''.join(loose)}</configuration>\n")
        theirs = sumo_reads(path)
        try:
            ours = read_sumocfg(path)
        except ValueError as exc:
            assert theirs is None or lines, (path.read_text(), str(exc), theirs)
            return
        assert theirs is not None, (path.read_text(), ours)
        assert {k: v for k, v in ours.items() if k not in lines} == \
            {k: v for k, v in theirs.items() if k not in lines}, path.read_text()
        for k in lines & set(theirs):
            assert ours[k].strip() == theirs[k].strip(), path.read_text()


def test_a_port_written_as_text_is_seen(tmp_path):
    """<remote-port>47811</remote-port> opens a TraCI server in SUMO: the policy sees it."""
    from sumo_formation.sumo import options

    path = tmp_path / "port.sumocfg"
    path.write_text("<configuration><traci_server><remote-port>47811</remote-port>"
                    "</traci_server></configuration>")
    assert read_sumocfg(path) == {"remote-port": "47811"}
    with pytest.raises(ValueError, match="remote-port"):
        options.check_config(read_sumocfg(path))
