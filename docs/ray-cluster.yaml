# An example for Ray's cluster launcher (`ray up docs/ray-cluster.yaml`) on machines you
# already have (on-premise, reachable by SSH): one head and the worker nodes listed below, each
# giving Ray all its cores. Then, on the head:
#   pomsrl experiment compare --episodes 5000 --seeds 5 --executor ray --address localhost:6379 --out /shared/compare
# See docs/results.md ("The paper's full scale, on a cluster"). Edit the addresses, the SSH user and
# the shared folder; nothing here is run by pomsrl itself.
cluster_name: pomsrl
provider:
  type: local
  head_ip: 10.0.0.10
  worker_ips: [10.0.0.11, 10.0.0.12, 10.0.0.13]
auth:
  ssh_user: pomsrl
  ssh_private_key: ~/.ssh/id_ed25519
min_workers: 3
max_workers: 3
# Every node gets a copy of this checkout and the same pinned environment (torch==2.13.0 is the
# CPU build, see pyproject.toml).
file_mounts:
  ~/pomsrl: /path/to/your/pomsrl/checkout
setup_commands:
  - python3.11 -m venv ~/pomsrl-venv
  - ~/pomsrl-venv/bin/pip install ~/pomsrl'[ray]'
  - ~/pomsrl-venv/bin/pomsrl fmus build
head_start_ray_commands:
  - ~/pomsrl-venv/bin/ray stop
  - ~/pomsrl-venv/bin/ray start --head --port=6379 --include-dashboard=false --disable-usage-stats
worker_start_ray_commands:
  - ~/pomsrl-venv/bin/ray stop
  - ~/pomsrl-venv/bin/ray start --address=$RAY_HEAD_IP:6379 --disable-usage-stats
