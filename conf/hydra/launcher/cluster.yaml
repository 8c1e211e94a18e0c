# A Slurm cluster through the submitit launcher: one job per sweep point, one GPU each.
# Experiment-agnostic; pick it on any sweep and name the partition:
#   mocap-track experiment=paper_ablation hydra/launcher=cluster hydra.launcher.partition=gpu device=cuda
# Each job runs `python` of the submitting environment (submitit pickles the task); the
# logs of each array job go to <sweep dir>/.submitit/<job id>/. Any sbatch option missing
# here goes into additional_parameters, e.g. hydra.launcher.additional_parameters.mail-type=END.
defaults:
  - submitit_slurm

# Required: the Slurm partition, from hydra.launcher.partition=NAME or else from sbatch's own
# SBATCH_PARTITION variable (a '???' would not work here: merging it keeps the plugin's null).
partition: ${oc.env:SBATCH_PARTITION}
timeout_min: 240        # a 300-frame run takes minutes on a GPU; static diffusion (200 particles) is the slowest
nodes: 1
tasks_per_node: 1
gpus_per_node: 1        # one GPU per job
cpus_per_task: 8        # decoding frames and the observation maps
mem_gb: 32
array_parallelism: 32   # at most this many jobs of the sweep at once
account: null
qos: null
constraint: null
