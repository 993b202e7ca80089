"""``python -m tinav.agent.explain`` runs :mod:`tinav.report.explain`: the command's first name, kept as a thin alias."""

import runpy

if __name__ == "__main__":
    runpy.run_module("tinav.report.explain", run_name="__main__", alter_sys=True)
