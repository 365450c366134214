# The RL teacher's swing-clearance fine-tune (2026-12-16, 2-core CPU, MuJoCo 4.1.0) and its checkpoints
# evaluated closed loop. The first evaluation is of the shipped final checkpoint (model_1200); the
# others compare intermediate checkpoints on the cells where they differ (written under /tmp).
birodiff rl-train --resume runs/rl_b/model_800.pt --iterations 1200 --envs 1024 --seed 0 \
  --reward feet_clearance=-4 --reward-param foot_clearance_target=0.08 --out runs/rl_clear   # 17 min
birodiff eval --controller rl:runs/rl_clear/model_1200.pt \
  --terrains flat,slope:deg=5.7,slope:deg=10.2,rough,rough_slope,steps,discrete --speeds 0.3,1.0 \
  --episodes 5 --duration 60 --out runs/eval_rl_clear
for m in 900 1000 1100 1150; do
  birodiff eval --controller rl:runs/rl_clear/model_$m.pt --terrains rough,steps,discrete --speeds 1.0 \
    --episodes 5 --duration 60 --out runs/evm$m
done
birodiff eval --controller rl:runs/rl_clear/model_950.pt --terrains steps,discrete --speeds 0.3,1.0 \
  --episodes 5 --duration 60 --out runs/ev950b
birodiff report runs/eval_rl_clear/results.json runs/evm{900,1000,1100,1150}/results.json \
  runs/ev950b/results.json --out docs/results/rl_teacher_swing

# The 6 cm target (not shipped): the teacher, then a merged student by the recipe on its demos
birodiff rl-train --resume <the previous teacher, iteration 800> --iterations 1200 --envs 1024 --seed 0 \
  --reward-param foot_clearance_target=0.06 --out runs/rl_clear06                          # 16 min
birodiff eval --controller rl:runs/rl_clear06/model_1200.pt \
  --terrains flat,slope:deg=10.2,rough,rough_slope,steps,discrete --speeds 0.3,1.0 --episodes 5 --duration 60 \
  --out runs/eval_rl_clear06                                                             # -> target006/
birodiff rl-demos --checkpoint runs/rl_clear06/model_1200.pt --terrains flat,slope:deg=5.7,slope:deg=10.2 \
  --speeds 0.3,1.0 --action-noise 0.05 --envs 16 --episode-s 5 --steps 25000 --seed 10 --out runs/data06/rl.h5
birodiff merge runs/data06/rl.h5 runs/data/mpc.h5 -o runs/data06/merged.h5
birodiff train --data runs/data06/merged.h5 --epochs 150 --lr 1e-3 --seed 0 --out runs/train06
birodiff eval --controller diffusion:runs/train06/best.pt \
  --terrains flat,slope:deg=5.7,slope:deg=10.2,rough,rough_slope,steps,discrete --speeds 0.3,1.0 \
  --episodes 5 --duration 60 --out runs/eval06                                           # -> target006_student/
