"""``python -m tinav.analysis`` runs :mod:`tinav.report.analysis`: the command's first name, kept as a thin alias."""

import runpy

if __name__ == "__main__":
    runpy.run_module("tinav.report.analysis", run_name="__main__", alter_sys=True)
