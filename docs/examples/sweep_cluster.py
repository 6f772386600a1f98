"""A sweep of two integrators at two timesteps on a dask cluster, here a local one of two workers."""

from omm_axes.app.sweep import IntegratorChoice, SweepSpec, local_cluster, run_sweep

spec = SweepSpec(
    integrators=(IntegratorChoice("paper"), IntegratorChoice("splitting")),
    timesteps_fs=(1.0, 2.1),
    molecules=(16,),
    steps=50,
    platform="Reference",
    run_files=False,
)

if __name__ == "__main__":  # dask starts its worker processes by importing this script
    with local_cluster(2) as address:  # or the address of a running scheduler, "tcp://head:8786"
        result = run_sweep(spec, "scan", scheduler=address, plots=False)
    for row in result.rows:  # also in scan/sweep.csv and scan/sweep.json
        print(row["task"], row["error"] if row["failed"] else f"relative energy range {row['rel_energy_range']:.1e}")
