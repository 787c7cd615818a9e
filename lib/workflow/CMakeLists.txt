ragruss_add_module(workflow DEPS ragruss::core)
