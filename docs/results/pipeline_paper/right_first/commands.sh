#!/bin/bash
# Session 6 experiment: the paper preset's recipe with MPC demos that start with the right foot (as the RL teacher).
set -e
B=.venv/bin/birodiff
$B mpc-demos --config runs/paper_right/right.json --terrains flat,slope:deg=5.7,slope:deg=10.2 --speeds 0.3,1.0 \
  --steps 41709 --episode-s 20 --action-noise 0.03 --envs 16 --seed 0 --noise-backoff 0.5 --workers 2 --out runs/paper_right/mpc.h5 --overwrite
$B merge runs/pipeline_paper/data/rl.h5 runs/paper_right/mpc.h5 -o runs/paper_right/merged.h5 --overwrite
$B train --data runs/paper_right/merged.h5 --epochs 200 --lr 1e-3 --seed 0 --save-every 50 --out runs/paper_right/train
.venv/bin/python -c "
import json
from eval.controllers import parse_controller
from eval.startup import startup_check, describe
r=startup_check(parse_controller('diffusion:runs/paper_right/train/best.pt')[1]); print(describe(r), flush=True); json.dump(r,open('runs/paper_right/startup.json','w'),indent=1)"
$B eval --controller diffusion:runs/paper_right/train/best.pt --terrains flat,slope:deg=10.2,slope:deg=18.4,rough,rough_slope,steps,discrete \
  --speeds 0.3,1.0 --episodes 10 --duration 60 --seed 0 --out runs/paper_right/eval --json > runs/paper_right/eval.json
echo ALLDONE
