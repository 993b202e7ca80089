"""Adapters of tinav's envs to the RL libraries researchers use; each needs its optional extra (``pip install "tinav[sb3]"``)."""
