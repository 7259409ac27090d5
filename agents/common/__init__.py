"""What training, evaluation and data share: the environment every agent acts in
(:mod:`~agents.common.envs`, its wrappers :mod:`~agents.common.wrappers`), the run-folder format
(:mod:`~agents.common.run_folder`) and the SB3 model in it (:mod:`~agents.common.models`), the
one bounded YAML loader (:mod:`~agents.common.safe_yaml`) and the long commands' stop on
SIGINT/SIGTERM (:mod:`~agents.common.stopping`)."""
