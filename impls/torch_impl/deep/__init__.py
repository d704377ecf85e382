"""Deep offline agents in PyTorch (float32): Alg. 2 on CORL's SAC and TD3 backbones, and the
Table 1 baselines. See ``impls/common/deep_configs.py`` for every setting and its source.

    networks.py      MLPs with CORL's initialisation, the tanh-Gaussian actor, twin critics, and
                     the critics' pass over the pseudo pairs by hand (the fused update paths)
    regularisers.py  the critic terms: the CVP prior term of Alg. 2 (the one function that
                     both the trainer and the contract's ``alg2_critic_loss`` call) with its
                     prior weight α (``PriorWeight``: the setting, or adaptive), and CQL's
    sac.py           SAC backbone (CORL's CQL code) + regulariser: cvp_sac, sac, cql; the faithful
                     update and the fused one the D4RL reports ran, walked through against Alg. 2
    td3.py           TD3 backbone + regulariser / BC term: cvp_td3, td3, td3_bc
    iql.py, bc.py    IQL and BC as CORL writes them
    base.py          what every agent shares: the data as tensors, batches, the generator, checkpoints
    agents.py        the framework's entry point for impls.common.training: make_agent, threads,
                     the checkpoint container
"""
