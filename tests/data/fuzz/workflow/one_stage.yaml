format: ragruss.workflow
