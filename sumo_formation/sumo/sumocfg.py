"""A user's SUMO configuration file (``.sumocfg``) read as options: what the scenario's
``sumo.config`` brings (its network, files, begin, step length, seed) and what a run
gives SUMO beside it. Standard library only (ElementTree, no sumolib): the scenario
layer imports it while loading a scenario."""

from __future__ import annotations

from pathlib import Path

#: Long names of the SUMO options read from a .sumocfg under their short synonyms.
SUMOCFG_SYNONYMS = {"n": "net-file", "net": "net-file", "r": "route-files",
                    "routes": "route-files", "a": "additional-files",
                    "additional": "additional-files", "b": "begin", "e": "end",
                    "c": "configuration-file"}


def read_sumocfg(path: str | Path) -> dict[str, str]:
    """The options of a SUMO configuration file, ``{long option name: value}``, read as
    SUMO reads them.

    SUMO's sections (``<input>``, ``<time>``, ...) are only grouping: every element
    without children is an option, under its name or a synonym (``<b>`` is ``begin``).
    Its value is the ``value`` attribute; where that is empty or absent, the ``v``
    attribute; where that is empty or absent too, the element's text (its line breaks
    dropped, as SUMO drops them). An option given no value is not set. An option given
    twice, in one element (``value`` and ``v``, or an attribute and text) or in two, is
    refused as SUMO refuses it. ``tests/sumo/test_sumocfg.py`` holds this against SUMO's
    own reading (``--save-configuration``). Raises OSError or ValueError (not a readable
    SUMO configuration)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"not well-formed XML ({exc})") from None
    if root.tag not in ("configuration", "sumoConfiguration"):
        raise ValueError(f"not a SUMO configuration (root element <{root.tag}>, expected "
                         "<configuration>)")
    out: dict[str, str] = {}
    for el in root.iter():
        if el is root or len(el):
            continue
        name = SUMOCFG_SYNONYMS.get(el.tag, el.tag)
        given = [x for x in (el.get("value", ""), el.get("v", "")) if x != ""]
        text = (el.text or "").replace("\r", "").replace("\n", "")
        if text.strip():
            given.append(text)
        if not given:
            continue
        if len(given) > 1 or name in out:
            raise ValueError(f"option '{name}' is given twice (SUMO refuses it: \"Could not "
                             f"set option '{name}' (probably defined twice)\")")
        out[name] = given[0]
    return out


def sumocfg_files(config: str | Path, value: str) -> list[Path]:
    """A .sumocfg file-list option (comma or space separated) as paths, a relative one
    resolved against the config's folder (as SUMO does)."""
    base = Path(config).resolve().parent
    items = [v for v in value.replace(",", " ").split() if v]
    return [(base / v).resolve() if not Path(v).is_absolute() else Path(v) for v in items]

