"""Framework-free pieces shared by the experiments: actor initialisation, configs, results I/O."""
