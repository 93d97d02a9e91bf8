"""Adapters that put the suite behind other libraries' APIs (not Gymnasium wrappers).

=====================================================  =============================================
module                                                 what it gives
=====================================================  =============================================
:mod:`spacegc_envs.integrations.sb3_vec_env`           the batched vector env as an SB3 ``VecEnv``
:mod:`spacegc_envs.integrations.sb3_n_plus_d`          N + D reward redistribution in SB3 rollouts
:mod:`spacegc_envs.integrations.torchrl_n_plus_d`      N + D reward redistribution on TorchRL batches
=====================================================  =============================================

Each imports its library only when called, so importing the package needs none of them. This layer
sits above :mod:`spacegc_envs.envs` and :mod:`spacegc_envs.wrappers` and nothing below imports it.
"""
