"""``python -m tinav.views`` runs :mod:`tinav.report.views`: the command's first name, kept as a thin alias."""

import runpy

if __name__ == "__main__":
    runpy.run_module("tinav.report.views", run_name="__main__", alter_sys=True)
