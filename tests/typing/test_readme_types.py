"""The public API type-checks for a user: the README's Python examples pass
`mypy --strict`, and the types are real (a wrong use is reported), so a
`py.typed` package with `Any` everywhere could not pass."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from rotorlink.protocol import message
from rotorlink.protocol.catalogue import MESSAGES

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
EXAMPLES = HERE / "readme_examples.py"


def readme_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return [textwrap.dedent(b).strip() for b in re.findall(r"```python\n(.*?)```", text, re.S)]


def example_bodies() -> dict[str, str]:
    src = EXAMPLES.read_text(encoding="utf-8")
    lines = src.splitlines()
    nodes = ast.parse(src).body
    out = {}
    for i, node in enumerate(nodes):
        if isinstance(node, ast.FunctionDef):
            # up to the next definition: a trailing comment belongs to the body
            end = nodes[i + 1].lineno - 1 if i + 1 < len(nodes) else len(lines)
            body = "\n".join(lines[node.body[0].lineno - 1:end])
            out[node.name] = textwrap.dedent(body).strip()
    return out


def mypy(path: Path, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    # a config of its own: the repository's sets ignore_missing_imports, under
    # which a rotorlink that mypy could not find would pass as Any
    cfg = tmp_path / "mypy.ini"
    cfg.write_text("[mypy]\nwarn_unused_ignores = True\n")
    return subprocess.run([sys.executable, "-m", "mypy", "--strict", "--config-file", str(cfg),
                           "--cache-dir", str(tmp_path / "cache"), "--no-error-summary",
                           str(path)], capture_output=True, text=True, timeout=600,
                          check=False, cwd=tmp_path)


def test_every_readme_python_block_is_collected() -> None:
    blocks, bodies = readme_blocks(), example_bodies()
    assert len(blocks) >= 4
    for block in blocks:
        assert block in bodies.values(), f"README block not in {EXAMPLES.name}:\n{block}"


def test_readme_examples_pass_mypy_strict(tmp_path: Path) -> None:
    r = mypy(EXAMPLES, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr


def test_wrong_uses_are_reported(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(textwrap.dedent("""\
        import rotorlink
        from rotorlink.protocol.messages import IMU

        m = IMU.build(t_us=1, accel=(0, 0, 1), gyro=(0, 0, 0), temp=0)
        a: float = m.scaled("accel")
        t: tuple[float, ...] = m.scaled("temp")
        name = input()
        reveal_type(m.scaled(name))
        with rotorlink.connect("loop://") as board:
            reveal_type(board.info)
            reveal_type(board.clock)
            s = board.subscribe("IMU").get(1.0)
            if s is not None:
                reveal_type(s.t_board_us)
        rec = rotorlink.record(board, "x.rlog")
        reveal_type(rec.records)
    """))
    out = mypy(bad, tmp_path).stdout
    assert re.search(r"bad\.py:5: error: Incompatible types in assignment \(expression has "
                     r"type \"tuple\[float, \.\.\.\]\", variable has type \"float\"\)", out), out
    assert re.search(r"bad\.py:6: error: Incompatible types in assignment \(expression has "
                     r"type \"float\"", out), out
    union = "float | tuple[float, ...]"
    assert f'bad.py:8: note: Revealed type is "{union}"' in out, out
    # the class, wherever in rotorlink it lives: never Optional, never Any
    assert re.search(r'bad\.py:10: note: Revealed type is "rotorlink(\.\w+)+\.BoardInfo"', out), out
    assert re.search(r'bad\.py:11: note: Revealed type is "rotorlink(\.\w+)+\.ClockSync"', out), out
    assert 'bad.py:14: note: Revealed type is "int"' in out, out
    assert 'bad.py:16: note: Revealed type is "int"' in out, out


def test_field_name_literals_match_the_catalogue() -> None:
    arrays = {f.name for m in MESSAGES.values() for f in m.fields
              if f.is_array and not f.is_tail}
    scalars = {f.name for m in MESSAGES.values() for f in m.fields
               if not f.is_array and not f.is_tail}
    assert not arrays & scalars, "a name is an array in one message and a scalar in another"
    assert set(message.ArrayFieldName.__args__) == arrays, "update ArrayFieldName"
    assert set(message.ScalarFieldName.__args__) == scalars, "update ScalarFieldName"


@pytest.mark.parametrize("package", ["rotorlink", "rotorlink.sim"])
def test_every_package_is_marked_typed(package: str) -> None:
    import importlib

    mod = importlib.import_module(package)
    assert mod.__file__ is not None
    assert (Path(mod.__file__).parent / "py.typed").is_file()
