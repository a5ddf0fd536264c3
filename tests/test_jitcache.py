"""numba's cache keys a kernel on its own file: every module that registers ``drop_stale`` must list each compiled
module it imports, directly or through others, or an edit there leaves a stale copy in its cache."""

import ast
import re
from pathlib import Path

import dualarm

PACKAGE = Path(dualarm.__file__).resolve().parent


def _imports(rel: str) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse((PACKAGE / rel).read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dualarm."):
            path = node.module[len("dualarm."):].replace(".", "/") + ".py"
            if (PACKAGE / path).is_file():
                out.add(path)
    return out


def _compiled(rel: str) -> bool:
    text = (PACKAGE / rel).read_text()
    return rel != "_jitcache.py" and ("@njit" in text or "@intrinsic" in text)


def _registered() -> dict[str, set[str]]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        m = re.search(r"drop_stale\(\s*\w+,\s*__file__,\s*(\[[^\]]*\])", path.read_text(), re.S)
        if m:
            found[path.relative_to(PACKAGE).as_posix()] = set(ast.literal_eval(m.group(1)))
    return found


def test_every_compiled_dependency_is_registered():
    registered = _registered()
    assert {"sim/loop.py", "sim/_qdmc_fused.py", "coordination/estimator.py"} <= set(registered)
    missing = {}
    for rel, deps in registered.items():
        seen, stack = set(), [rel]
        while stack:
            for other in _imports(stack.pop()):
                if other not in seen:
                    seen.add(other)
                    stack.append(other)
        need = {o for o in seen if o != rel and _compiled(o)}
        assert all((PACKAGE / d).is_file() for d in deps), f"{rel} lists a file that does not exist"
        if need - deps:
            missing[rel] = sorted(need - deps)
    assert missing == {}
