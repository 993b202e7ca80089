"""The agents and what they are made of.

- :mod:`~tinav.agent.registry`: every model by name (:class:`~tinav.agent.registry.ModelSpec`), the only place that
  knows which family a model belongs to;
- :mod:`~tinav.agent.agents`: the agents (BG-CMA, Graph-CMA, the low-level CMA family) and their decision step;
- :mod:`~tinav.agent.checkpoint`: saving and loading agents and the waypoint predictor;
- :mod:`~tinav.agent.actors`: evaluation actors (trained agents and baselines) and the batched rollout;
- parts: :mod:`~tinav.agent.encoders` (CNNs, waypoint predictor), :mod:`~tinav.agent.text` (MiniLM),
  :mod:`~tinav.agent.waypoints` (ground truth, NMS), :mod:`~tinav.agent.candidates`, :mod:`~tinav.agent.detect`,
  :mod:`~tinav.agent.erg` (ERG, GCN, L_G), :mod:`~tinav.agent.policy` (BG-CMA, Graph-CMA), :mod:`~tinav.agent.cma`,
  :mod:`~tinav.agent.oracles`;
- pretraining: :mod:`~tinav.agent.pretrain` (waypoint predictor), :mod:`~tinav.agent.pretrain_rgb` (RGB encoder).
"""
