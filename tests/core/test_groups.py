"""The Gaussian group ids are defined once (pdgs.groups); the WGSL stages that spell them as
`const GROUP_<NAME>: u32 = <id>u;` must agree with it."""

from __future__ import annotations

import re

from pdgs.groups import FACE, GROUPS, RIGID, STATIC

from media import REPO

_CONST = re.compile(r"^\s*const\s+GROUP_([A-Z_]+)\s*:\s*u32\s*=\s*(\d+)u?\s*;", re.MULTILINE)


def wgsl_group_ids(source: str) -> dict[str, int]:
    """{NAME: id} of the `const GROUP_NAME: u32 = Nu;` lines of a WGSL source."""
    return {name: int(value) for name, value in _CONST.findall(source)}


def test_parser_reads_a_known_source():
    src = "const GROUP_STATIC: u32 = 0u;\n  const GROUP_FACE : u32 = 7u; // x\nconst OTHER: u32 = 1u;\n"
    assert wgsl_group_ids(src) == {"STATIC": 0, "FACE": 7}


def test_python_ids_are_distinct_and_small():
    assert (STATIC, RIGID, FACE) == (GROUPS["STATIC"], GROUPS["RIGID"], GROUPS["FACE"])
    assert len(set(GROUPS.values())) == len(GROUPS) and all(0 <= v < 256 for v in GROUPS.values())  # uint8


def test_wgsl_group_ids_equal_python():
    found = {}
    for path in sorted((REPO / "shaders").rglob("*.wgsl")):
        for name, value in wgsl_group_ids(path.read_text()).items():
            assert name in GROUPS, f"{path.name}: GROUP_{name} is not in pdgs.groups"
            assert value == GROUPS[name], f"{path.name}: GROUP_{name} = {value}, pdgs.groups says {GROUPS[name]}"
            found[name] = value
    assert {"STATIC", "FACE"} <= set(found)  # the deform stage's branches
