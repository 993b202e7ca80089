"""``python -m tinav.results`` runs :mod:`tinav.report.results`: the command's first name, kept as a thin alias."""

import runpy

if __name__ == "__main__":
    runpy.run_module("tinav.report.results", run_name="__main__", alter_sys=True)
