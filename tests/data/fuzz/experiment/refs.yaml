format: ragruss.experiment
format_version: 1
name: t
params: {seed: 3}
#set steps.b.args.seed=${params.seed}
steps:
  a: {command: phantom, args: {subjects: 2, seed: "${params.seed}"}}
  b: {command: demos, args: {volumes: "${a}", seed: "${a:info.x}"}}
  c: {command: dataset, args: {demos: "${c}"}}
