# Hydra's Ray launcher on a local Ray instance: no dashboard, one CPU per job. Ray's processes (gcs_server,
# raylet, dashboard agent, workers) listen on every address whatever ray.init is told, so dqnrepro
# starts such a sweep only inside a loopback-only network namespace (unshare -n; ip link set lo up), or
# with ray_accept_exposure=true.
#   python -m dqnrepro.train -m +experiment=cartpole seed=0,1 hydra/launcher=ray_local
# A real cluster: add hydra.launcher.ray.init.address=<head address> (jobs then need a shared
# MLFLOW_TRACKING_URI, e.g. `make server` behind a tunnel). Needs the ray extra: pip install -e ".[ray]".
defaults:
  - ray          # the plugin's own schema
  - _self_

ray:
  init:
    address: null              # null: start a local instance
    include_dashboard: false
    _node_ip_address: 127.0.0.1
    num_cpus: null             # null: all cores
  remote:
    num_cpus: 1
