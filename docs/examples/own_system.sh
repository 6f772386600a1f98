python own_system.py   # writes system.xml and state.xml
omm-axes run --system system.xml --state state.xml --integrator splitting --timestep 2 --steps 40 \
    --report-interval 10 --platform CPU --output mine
ls mine
