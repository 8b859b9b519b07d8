# @package _global_
# Any registered Gymnasium id: `env=<id>` on the command line selects this file with env.id=<id>.
env:
  name: ${.id}
  id: ???
