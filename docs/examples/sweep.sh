cat > scan.toml <<'TOML'
integrators = ["paper", "splitting"]
timesteps_fs = [1.0, 2.1]
molecules = [16]
steps = 20
platform = "Reference"
run_files = false
TOML
omm-axes sweep scan.toml --workers 0 --output scan   # 0: in this process; default: a local cluster, one worker a core
omm-axes sweep --resume --output scan --workers 0    # nothing left to run: every task is done
cut -d, -f1-6 scan/sweep.csv
