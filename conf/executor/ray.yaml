# Ray actors (core/executors/ray.py; pip install 'semloc[ray]'): build-map's per-image work and localize's
# queries on a Ray cluster ($RAY_ADDRESS or `address`) or on a local Ray instance started here. Each actor
# builds the components once from the config; results come back to this process, the one writer.
# workers: auto = the cluster's CPUs / num_cpus | N
name: ray
workers: auto
address: null          # null: $RAY_ADDRESS, else a local instance
num_cpus: 1            # per actor (its torch threads)
num_gpus: 0            # per actor: 1 puts each actor's models on its own GPU (with device=cuda)
max_retries: 3         # an actor that dies is restarted and its item run again
local_cpus: null       # the local instance's CPUs (null: all)
