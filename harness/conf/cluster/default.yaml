# Slurm settings of `--backend slurm` (harness/backends.py): one trial is one array task, submitted through submitit.
# `--cluster NAME` reads harness/conf/cluster/NAME.yaml; `--cluster FILE.yaml` a file of your own with these keys.
# Every key is checked before anything is submitted; a key left out takes the value below.
partition: null        # null: Slurm's default partition; else one that `sinfo` lists
account: null          # --account (null: your default)
qos: null              # --qos (null: the partition's default)
time_limit_min: 480    # each job's limit (8 h); a longer trial spans jobs by checkpoint and requeue; the paper budget checkpoints every 50k steps
cpus_per_task: 1       # one torch thread per trial
mem_gb: 4              # memory per job; each trial's need (its replay buffer above all) is checked against it
gpus_per_node: 0       # > 0: the trials train with device=cuda
constraint: null       # --constraint (a node feature, e.g. "intel")
array_parallelism: 64  # array tasks running at once (Slurm's %N of --array)
signal_delay_s: 120    # USR2 this long before the time limit: the job is requeued, its trial resumes from its last checkpoint
setup: []              # shell lines run before the trial in each job, e.g. ["module load python/3.11", "source ~/venv/bin/activate"]
sbatch: {}             # further sbatch options, e.g. {exclude: "node[3-4]", mail-type: END, mail-user: me@lab.org, hold: true}; each
                       # becomes `#SBATCH --name=value` (true: `--name`); one that the harness or submitit sets (time, mem, array, ...) is refused
