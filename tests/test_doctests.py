"""The examples in docstrings are run, so a stale one fails (the Scenario
example once claimed 115 parameters when there were 172). Every module of the
package that holds an example must be listed here: a new one cannot be missed."""
import doctest
import sys
from pathlib import Path

import pytest

import quadsmc

PACKAGE = Path(quadsmc.__file__).parent
#: modules whose docstring examples run; the registry test below keeps it complete
MODULES = ["quadsmc.scenario.params", "quadsmc.engine.runner", "quadsmc.study.sweep",
           "quadsmc.scenario.modes", "quadsmc.study.frames", "quadsmc.laws"]


def module(name):
    __import__(name)
    return sys.modules[name]   # not getattr: a module may share its name with a function


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_hold(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)      # an example that writes writes here
    res = doctest.testmod(module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                          verbose=False, report=True)
    assert res.attempted > 0, f"{name} has no examples: drop it from MODULES"
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples of {name} fail (see above)"


def test_every_module_with_examples_is_run():
    with_examples = set()
    for path in PACKAGE.rglob("*.py"):
        if ">>> " in path.read_text():
            rel = path.relative_to(PACKAGE.parent).with_suffix("")
            with_examples.add(".".join(rel.parts).removesuffix(".__init__"))
    assert with_examples == set(MODULES)
