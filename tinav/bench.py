"""``python -m tinav.bench`` runs :mod:`tinav.report.bench`: the command's first name, kept as a thin alias."""

import runpy

if __name__ == "__main__":
    runpy.run_module("tinav.report.bench", run_name="__main__", alter_sys=True)
