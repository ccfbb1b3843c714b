"""Every bad scene input tried (issues 10 and 12) and what `load_scene` (so ``vansfem check``) says now.

``python -m vansfem.runs.bad_inputs`` prints the Markdown table; ``--write docs/reliability.md`` puts it
between the markers of that file. tests/runs/test_scene_bad_inputs.py checks that the committed table is
what this module produces and that every case ends in a `SceneError` (or, where the case is a working
scene, in a scene), so the table cannot drift from the code.
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from vansfem.runs.scene import SceneError, load_scene

__all__ = ["CASES", "BadInput", "outcome", "table"]

_FLUID = '[fluid]\nmodel = "A"\nstokes = 0.5\ndensity_ratio = 1.6\n'

START = "<!-- bad-inputs:start (python -m vansfem.runs.bad_inputs --write docs/reliability.md) -->"
END = "<!-- bad-inputs:end -->"


@dataclass(frozen=True)
class BadInput:
    """One input: a label, the file's bytes (or a directory), and whether it is meant to be refused."""

    label: str
    content: bytes | None
    refused: bool = True


def _t(label: str, text: str, refused: bool = True) -> BadInput:
    return BadInput(label, text.encode("utf-8"), refused)


CASES: tuple[BadInput, ...] = (
    _t('geometry.aspect_ratio = "0.5"', '[geometry]\naspect_ratio = "0.5"\n'),
    _t("geometry.aspect_ratio = true", "[geometry]\naspect_ratio = true\n"),
    _t('fluid.drag_exponent = "one"', _FLUID + 'drag_exponent = "one"\n'),
    _t("particles.diameter = [0.00015]", "[particles]\ndiameter = [0.00015]\n"),
    BadInput("a Latin-1 (non-UTF-8) file", 'name = "caf\u00e9"\n'.encode("latin-1")),
    BadInput("a UTF-16 file", 'name = "x"\n'.encode("utf-16")),
    BadInput("a directory given as the scene", None),
    _t("an empty file", ""),
    _t("a file with comments only", "# nothing here\n\n# still nothing\n"),
    _t("a file that is not TOML", "aspect_ratio: 0.5\n"),
    _t("geometry.tank_length = inf", "[geometry]\ntank_length = inf\n"),
    _t("geometry.tank_length = 1e6", "[geometry]\ntank_length = 1e6\n"),
    _t("contact.friction = inf", "[contact]\nfriction = inf\n"),
    _t("contact.dt_safety = inf", "[contact]\ndt_safety = inf\n"),
    _t("gravity = nan", "gravity = nan\n"),
    _t('particles.seed = "abc"', '[particles]\nseed = "abc"\n'),
    _t("particles.seed = 1.5", "[particles]\nseed = 1.5\n"),
    _t("particles.seed = -1", "[particles]\nseed = -1\n"),
    _t("name = 7", "name = 7\n"),
    _t('name = ""', 'name = ""\n'),
    _t("output.folder = 42", "[output]\nfolder = 42\n"),
    _t("fluid.deps_dt = 0", _FLUID + "deps_dt = 0\n"),
    _t("output.frames = 2.5", "[output]\nframes = 2.5\n"),
    _t('fluid.inertia = "no"', _FLUID + 'inertia = "no"\n'),
    _t('contact.law = "hertz"', '[contact]\nlaw = "hertz"\n'),
    _t("particles.density = inf", "[particles]\ndensity = inf\n"),
    _t("particles.diameter = -1e-4", "[particles]\ndiameter = -1e-4\n"),
    _t("fluid.density = 3000 with particles.density = 2500",
       '[fluid]\nmodel = "A"\ndensity = 3000.0\nviscosity = 1e-3\n'),
    _t("fluid.stokes without fluid.density_ratio", '[fluid]\nmodel = "A"\nstokes = 0.5\n'),
    _t("particles.solid_fraction = 0.565, contact.friction = 0.5, geometry.depth = 10",
       "[geometry]\ndepth = 10.0\n[particles]\nsolid_fraction = 0.565\n[contact]\nfriction = 0.5\n"),
    _t("contact.restitution = 1e-6", "[contact]\nrestitution = 1e-6\n"),
    _t("contact.restitution = 0.2, contact.dt_safety = 5", "[contact]\nrestitution = 0.2\ndt_safety = 5.0\n"),
    _t("fluid.kernel_width = 0.25", _FLUID + "kernel_width = 0.25\n"),
    _t('fluid.kernel = "cell" (cell_size = 1, depth = 3)',
       "[geometry]\ndepth = 3.0\n" + _FLUID + 'kernel = "cell"\n'),
    _t("fluid.cell_size = 0.25 (a working scene: projected peak 0.651, runs)", _FLUID + "cell_size = 0.25\n",
       refused=False),
    _t('fluid.model = "C"', '[fluid]\nmodel = "C"\n'),
    _t("fluid.modle = \"A\" (unknown key)", '[fluid]\nmodle = "A"\n'),
    _t("[fluids] (unknown section)", '[fluids]\nmodel = "A"\n'),
    _t("contact.restitution = 0.1 (issue 10: a settled bed jitters, the guard is quiet)",
       "[contact]\nrestitution = 0.1\n"),
    _t("fluid.reuse_tolerance = 2", _FLUID + "reuse_tolerance = 2.0\n"),
    _t('fluid.reuse_tolerance = "none"', _FLUID + 'reuse_tolerance = "none"\n'),
)


def outcome(case: BadInput) -> tuple[str, bool]:
    """(the first line of what `load_scene` says, whether it refused with a `SceneError`)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.toml"
        if case.content is None:
            path.mkdir()
        else:
            path.write_bytes(case.content)
        try:
            load_scene(path)
        except SceneError as err:
            return str(err).replace(str(path), "scene.toml").splitlines()[0], True
        return "accepted", False


def table() -> str:
    """The Markdown table: input, outcome now (the first line of the message)."""
    rows = ["| # | input | outcome of `vansfem check` now (first line) |", "|---|---|---|"]
    for i, case in enumerate(CASES, 1):
        text, refused = outcome(case)
        cell = f"SceneError: {text}" if refused else "accepted (runs)"
        rows.append(f"| {i} | `{case.label}` | {cell.replace('|', '/')} |")
    return "\n".join(rows) + "\n"


def write(doc: str | Path) -> None:
    """Replace the table between the markers of ``doc``."""
    doc = Path(doc)
    text = doc.read_text()
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    doc.write_text(head + START + "\n" + table() + END + tail)


def main(argv: list[str] | None = None) -> int:
    """Print the table, or ``--write DOC`` it into DOC."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--write"]:
        write(argv[1])
    else:
        sys.stdout.write(table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
