"""``tinav``: one command for every tool, ``tinav train ...`` being ``python -m tinav.train ...``.

Installed as a console script (``pyproject.toml``), and runnable as ``python -m tinav``. Each subcommand runs its
module as ``python -m`` would, with the rest of the command line, and its ``--help`` names it ``tinav <subcommand>``.
"""

from __future__ import annotations

import runpy
import sys

from tinav import cli

COMMANDS = {
    "train": ("tinav.train", "train an agent"),
    "eval": ("tinav.eval", "evaluate an agent on a split (VLN-CE's metrics, JSON)"),
    "demo": ("tinav.demo", "film an agent on one episode (MP4 or GIF)"),
    "data": ("tinav.data", "generate, check, replay and describe R2R-CE datasets"),
    "zoo": ("tinav.agent.zoo", "the trained agents shipped with tinav"),
    "pretrain": ("tinav.agent.pretrain", "pretrain the waypoint predictor and its depth CNN"),
    "pretrain-rgb": ("tinav.agent.pretrain_rgb", "pretrain the RGB CNN on simulator labels"),
    "views": ("tinav.views", "render the sensors' views of a house"),
    "bench": ("tinav.bench", "speed benchmarks (JSON)"),
    "analysis": ("tinav.analysis", "paired comparisons, attention, grounding and other analyses"),
    "results": ("tinav.results", "the results tables, from the committed eval JSON"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    rows = "\n".join(f"  {name:<{width}}  {what}" for name, (_, what) in COMMANDS.items())
    return f"usage: tinav <command> [options]   (tinav <command> --help for its options)\n\ncommands:\n{rows}\n"


def main(argv: list[str] | None = None) -> None:
    """Run ``tinav <command> [options]``."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help"):
        print(usage(), end="")
        raise SystemExit(0 if args else 2)
    if args[0] not in COMMANDS:
        print(f"error: tinav: unknown command {args[0]!r}; choose from {', '.join(COMMANDS)}", file=sys.stderr)
        raise SystemExit(2)
    module = COMMANDS[args[0]][0]
    cli.PROG = f"tinav {args[0]}"
    sys.argv = [cli.PROG, *args[1:]]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
