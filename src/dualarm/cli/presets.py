"""``dualarm presets``: the shipped scenario presets, one aligned line each."""

from __future__ import annotations


def add_parser(sub) -> None:
    sub.add_parser("presets", help="list the shipped scenario presets", description="List the scenario presets shipped with dualarm.")


def run(args) -> int:
    from dualarm.task.scenario import load_scenario, preset_names

    names = preset_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {load_scenario(name).description}")
    return 0


