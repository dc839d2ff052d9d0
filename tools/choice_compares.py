"""Count the places that pick a choice by comparing its name as a string, outside a registry.

A choice (agent network, layout, mixer, hypernetwork activation, state norm, controller,
demonstrations, demonstration loss, reward, job, algorithm) should be looked up in one registry
(`rlhab.choices`, `rlhab.rewards.REWARDS`); every `x == "set"` or `job in ("train", "evaluate")` elsewhere is a second
place that knows the names. This walks the AST of every module under rlhab/ and counts each
comparison (==, !=, in, not in) that has a string constant from CHOICES on one side, directly or
inside a tuple, list or set literal. A comparison whose other side ends in a name of
NOT_CHOICES (the decode helper's and the Ray address's `mode`, the planner's `objective`), an
observation `kind` (paper, waypoint) and a benchmark's `name` in rlhab/bench.py are other
settings that share a word, and are left out.

    python tools/choice_compares.py          # total, then file:line: code for each
    python tools/choice_compares.py --quiet  # the total alone
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "rlhab"

CHOICES: dict[str, set[str]] = {
    "agent network": {"mlp", "set"},
    "layout": {"flat", "set"},
    "mixer": {"qmix", "vdn", "none"},
    "hypernetwork activation": {"relu", "leaky_relu", "elu"},
    "state norm": {"none", "layernorm", "running"},
    "controller": {"greedy", "lookahead", "qmix", "baseline"},
    "demonstrations": {"none", "greedy", "lookahead"},
    "demonstration loss": {"none", "margin"},
    "reward": {"paper", "coverage"},
    "job": {"baseline", "train", "evaluate"},
    "algorithm": {"qmix", "mappo", "ippo", "masac", "isac", "qmix-benchmarl", "vdn-benchmarl", "iql-benchmarl"},
}
NAMES = set().union(*CHOICES.values())
NOT_CHOICES = {"mode", "objective"}
OBSERVATION_KINDS = {"paper", "waypoint"}
BENCHMARK_NAMES = ("bench.py", "name")  # `rlhab bench --only train` names a benchmark, not a job


def _strings(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return [e.value for e in node.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)]
    return []


def _tail(node: ast.AST) -> str:
    """The last name of an operand: `cfg.agent_net` -> agent_net, `d.get('kind')` -> kind."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" and node.args:
        return _strings(node.args[0])[0] if _strings(node.args[0]) else ""
    if isinstance(node, ast.Subscript):
        return _strings(node.slice)[0] if _strings(node.slice) else _tail(node.value)
    return ""


def _is_observation_kind(node: ast.Compare, words: set[str]) -> bool:
    operands = [node.left, *node.comparators]
    return words <= OBSERVATION_KINDS and any(_tail(o) == "kind" for o in operands)


def compares(path: Path) -> list[tuple[int, str]]:
    """(line, source) of every string comparison on a choice name in one module."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.Compare) or not all(isinstance(o, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for o in node.ops):
            continue
        operands = [node.left, *node.comparators]
        words = {s for o in operands for s in _strings(o)}
        if not words & NAMES or any(_tail(o) in NOT_CHOICES for o in operands) or _is_observation_kind(node, words):
            continue
        if path.name == BENCHMARK_NAMES[0] and any(_tail(o) == BENCHMARK_NAMES[1] for o in operands):
            continue
        found.append((node.lineno, ast.unparse(node)))
    return sorted(found)


def main(argv: list[str]) -> int:
    hits = [(p.relative_to(ROOT.parent), line, src) for p in sorted(ROOT.rglob("*.py")) for line, src in compares(p)]
    print(f"{len(hits)} string comparisons on choice names outside registries")
    if "--quiet" not in argv:
        for path, line, src in hits:
            print(f"  {path}:{line}: {src}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
