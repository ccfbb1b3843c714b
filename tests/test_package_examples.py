"""The worked example in each subpackage's docstring runs as written (the first code a user reads)."""

import importlib
import textwrap

import pytest

PACKAGES = ["vansfem.vans", "vansfem.coupling", "vansfem.ibm", "vansfem.runs"]


def example(package: str) -> str:
    doc = importlib.import_module(package).__doc__
    assert "Example" in doc and "::" in doc, f"{package} has no worked example"
    block = doc.split("::", 1)[1]
    lines = []
    for line in block.splitlines()[1:]:
        if line.strip() and not line.startswith("    "):
            break
        lines.append(line)
    return textwrap.dedent("\n".join(lines))


@pytest.mark.parametrize("package", PACKAGES)
def test_the_package_example_runs(package):
    if package in ("vansfem.vans", "vansfem.coupling"):
        pytest.importorskip("dolfinx_solver")
    exec(compile(example(package), f"<{package} example>", "exec"), {})


def test_every_package_exports_what_it_lists():
    for package in PACKAGES:
        mod = importlib.import_module(package)
        assert mod.__all__ == sorted(mod.__all__)
        for name in mod.__all__:
            assert getattr(mod, name) is not None, f"{package}.{name}"
