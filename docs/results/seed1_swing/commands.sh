# The new recipe (RL teacher with its swing-clearance fine-tune) trained with seed 1 (2026-12-16, 2-core CPU)
birodiff train --data runs/data/merged.h5 --epochs 150 --lr 1e-3 --seed 1 --out runs/train7_seed1   # 11 min
birodiff eval --controller diffusion:runs/train7_seed1/best.pt \
  --terrains flat,slope:deg=5.7,slope:deg=10.2,rough,rough_slope,steps,discrete --speeds 0.3,1.0 \
  --episodes 5 --duration 60 --out runs/eval7_seed1
# start-up check as `birodiff ship` runs it: 0.3 m/s 1/10 fell, 1 m/s 1/10 fell (0.76 s, tilt)
python -c "from eval.controllers import parse_controller; from eval.startup import startup_check, describe; \
_, make = parse_controller('diffusion:runs/train7_seed1/best.pt', seed=0); print(describe(startup_check(make)))"
