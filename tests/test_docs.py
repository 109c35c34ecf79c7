"""The documentation cannot drift: docs/api.md is what tools/make_api.py writes from the
docstrings, and every callable of the public API it lists has type hints."""
import inspect
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import make_api  # noqa: E402


def test_api_reference_is_current():
    assert (ROOT / "docs" / "api.md").read_text(encoding="utf-8") == make_api.render(), \
        "docs/api.md is stale: run .venv/bin/python tools/make_api.py"


def _callables():
    return [(name, obj) for name, obj in make_api.public_callables()
            if not inspect.isclass(obj)]


@pytest.mark.parametrize("name, obj", _callables(), ids=[n for n, _ in _callables()])
def test_public_api_has_type_hints(name, obj):
    func = obj.fget if isinstance(obj, property) else obj
    sig = inspect.signature(func)
    missing = [p.name for p in sig.parameters.values()
               if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL,
                                                                   p.VAR_KEYWORD)
               and p.annotation is p.empty]
    assert not missing, f"{name}: parameters without a type hint: {missing}"
    assert sig.return_annotation is not sig.empty, f"{name}: no return type hint"
