"""pdgs-batch's manifest (docs/scale.md) without Ray: the committed example reads, bad manifests are
one clear line and exit 2, fingerprints change with an input and everything below it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pdgs.errors import FormatError
from pdgs.scale.batch import main
from pdgs.scale.manifest import load_manifest
from pdgs.scale.work import command_args, fingerprints, output_path

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "batch.toml"


def test_the_example_reads_with_its_dependencies_in_order(tmp_path):
    m = load_manifest(EXAMPLE)
    assert list(m.items) == ["clip", "avatar", "bundle", "peter", "mother", "report"]
    assert m.items["avatar"].deps == ("clip",) and m.items["report"].deps == ("bundle", "clip")
    order = m.order()
    assert order.index("clip") < order.index("avatar") < order.index("bundle") < order.index("peter")
    assert m.dependents("avatar") == ["bundle", "peter", "mother", "report"]
    args = command_args(m, m.items["peter"], tmp_path)
    assert args[0] == str(tmp_path / "bundle") and args[args.index("--out") + 1] == str(tmp_path / "peter.mp4")
    assert Path(args[args.index("--audio") + 1]).is_file()  # relative to the manifest's folder
    assert output_path(tmp_path, m.items["avatar"]) == tmp_path / "avatar"


def _write(tmp_path: Path, body: str) -> Path:
    (tmp_path / "clip.mp4").write_bytes(b"x")
    p = tmp_path / "m.toml"
    p.write_text("version = 1\n" + body)
    return p


GOOD_PREPARE = '[[prepare]]\nid = "clip"\nvideo = "clip.mp4"\n'


@pytest.mark.parametrize("body, words", [
    ('[[prepare]]\nid = "clip"\nvideo = "missing.mp4"\n', "neither an item id nor an existing path"),
    (GOOD_PREPARE + 'colour = "red"\n', "unknown key 'colour'"),
    (GOOD_PREPARE + '[[train]]\nid = "clip"\ndataset = "clip"\n', "used twice"),
    (GOOD_PREPARE + '[[export]]\nid = "b"\nrun = "clip"\n', "names a prepare item"),
    (GOOD_PREPARE + '[[train]]\nid = "a"\ndataset = "clip"\nargs = ["--out", "x"]\n', "must not set --out"),
    (GOOD_PREPARE + '[[train]]\nid = "a"\ndataset = "clip"\nafter = ["b"]\n'
     '[[export]]\nid = "b"\nrun = "a"\n', "cycle: a -> b -> a"),
    (GOOD_PREPARE + '[[train]]\nid = "a"\ndataset = "clip"\nresources = {gpus = 1}\n', "unknown resource 'gpus'"),
    (GOOD_PREPARE + '[[render]]\nid = "a"\n', "unknown table 'render'"),
    ('', "no items"),
])
def test_a_bad_manifest_is_one_line_and_exit_2(tmp_path, capsys, body, words):
    path = _write(tmp_path, body)
    with pytest.raises(FormatError, match=words.replace("(", r"\(")):
        load_manifest(path)
    assert main([str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pdgs-batch: error: ") and words in err[0]
    assert not (tmp_path / "out").exists()


def test_not_toml_and_wrong_version(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text("version = [\n")
    with pytest.raises(FormatError, match="not valid TOML"):
        load_manifest(p)
    p.write_text("version = 2\n")
    with pytest.raises(FormatError, match="needs version = 1"):
        load_manifest(p)


def test_fingerprints_follow_an_input_and_what_depends_on_it(tmp_path):
    path = _write(tmp_path, GOOD_PREPARE + '[[train]]\nid = "a"\ndataset = "clip"\n'
                  '[[train]]\nid = "other"\ndataset = "clip.mp4"\nargs = ["--seed", "1"]\n')
    m = load_manifest(path)
    out = tmp_path / "out"
    before = fingerprints(m, out)
    assert fingerprints(load_manifest(path), out) == before  # stable
    (tmp_path / "clip.mp4").write_bytes(b"changed video")
    after = fingerprints(m, out)
    assert after["clip"] != before["clip"] and after["a"] != before["a"]
    path.write_text(path.read_text().replace('"--seed", "1"', '"--seed", "2"'))
    assert fingerprints(load_manifest(path), out)["other"] != after["other"]


def test_without_ray_it_says_so_in_one_line(tmp_path):
    # a fresh interpreter in which `import ray` fails, as where the [scale] extra is not installed
    code = ("import sys; sys.modules['ray'] = None\nfrom pdgs.scale.batch import main\n"
            "sys.exit(main(sys.argv[1:]))")
    res = subprocess.run([sys.executable, "-P", "-c", code, str(EXAMPLE), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, env=dict(os.environ), timeout=120)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "pdgs-batch: error: pdgs-batch needs Ray: pip install 'pdgs[scale]' (setup.sh installs it)"]
