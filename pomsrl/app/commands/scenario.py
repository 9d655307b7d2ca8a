"""``pomsrl scenario export-ssp``: write a scenario as an SSP 1.0 archive for other co-simulation tools."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl scenario ...`` to the top-level parser."""
    scenario = subparsers.add_parser("scenario", help="convert scenarios (export as SSP 1.0)")
    actions = scenario.add_subparsers(dest="scenario_command", metavar="ACTION", required=True)
    export = actions.add_parser(
        "export-ssp",
        help="write a scenario as an SSP 1.0 system (.ssp) that libcosim and other SSP tools run",
    )
    export.add_argument("scenario", help="scenario TOML, or the name of a shipped one (e.g. car_following)")
    export.add_argument("--out", type=Path, required=True, help="the .ssp file to write")
    export.set_defaults(handler=_export_ssp)


def _export_ssp(args: argparse.Namespace) -> int:
    from pomsrl.carfollowing.defaults import scenario_file
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.cosim.ssp_export import export_ssp
    from pomsrl.fmus import ensure_built

    scenario = load_scenario(scenario_file(args.scenario))
    ensure_built(instance.fmu for instance in scenario.instances.values())
    notes = export_ssp(scenario, args.out)
    print(f"wrote {args.out} ({len(scenario.instances)} components; runs again with `pomsrl simulate {args.out}`)")
    if notes:
        print("other SSP tools will not see (kept for pomsrl in the org.pomsrl.scenario annotation):")
        for note in notes:
            print(f"  - {note}")
    return 0
