"""What tinav reports about its runs: tables, analyses, benchmarks and pictures made from what the CLIs below wrote.

- :mod:`~tinav.report.results`: the README's results tables from eval JSON (``python -m tinav.results``);
- :mod:`~tinav.report.analysis`: paired comparisons of two agents and the selectivity of their attention
  (``python -m tinav.analysis``);
- :mod:`~tinav.report.explain`: one Graph-CMA episode's ERG and attention (``python -m tinav.agent.explain``);
- :mod:`~tinav.report.bench`: the benchmarks, as JSON (``python -m tinav.bench``);
- :mod:`~tinav.report.views`: sensor views and a map of a house, as PNG (``python -m tinav.views``).

Each keeps its first ``python -m`` name through a thin alias module.
"""
