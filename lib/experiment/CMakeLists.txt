ragruss_add_module(experiment
  DEPS ragruss::core)
