# Two set-up commands on a fresh machine:  `make demo` (the main job)  and  `make test`.
# Each creates the virtual environment and installs everything it needs the first time.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out/demo

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PY) >/dev/null || { echo "need $(PY)"; exit 1; }
	@# Offscreen GL for rendering (EGL/Mesa); installed only when missing.
	@if ! ldconfig -p | grep -q libEGL_mesa; then \
	  (apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libgles2) >/dev/null; fi
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	@# The CPU wheel of torch, pinned (never a CUDA build).
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

TERRAINS := flat,slope:deg=10.2,rough,rough_slope,steps,discrete
demo: $(STAMP)
	$(BIN)/birodiff model-check
	$(BIN)/birodiff eval --controller diffusion_dagger_delay --controller diffusion --controller rl --controller mpc \
	  --controller bc --terrains $(TERRAINS) --speeds 0.3,1.0 --episodes 2 --duration 10 --out $(OUT) --overwrite
	$(BIN)/birodiff eval --controller diffusion_dagger_delay --terrains $(TERRAINS) --speeds 1.0 --episodes 1 \
	  --duration 10 --video gif --out $(OUT)/gifs --overwrite

test: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/pytest

# The suite without the closed-loop walks of shipped checkpoints and the wheel test (about a minute).
test-fast: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .
	$(BIN)/pytest -m "not slow and not closed_loop"

# The RL teacher from random weights under the current code: rl-train's defaults (flat ground and
# 5.7/10.2/14 deg slopes, Bolt's field randomisation grown in over the first 200 of 700 PPO
# iterations of 1024 robots; 35 min on the 2-core AMD EPYC of 2026-12-18), packed as checkpoints/rl
# with the command that rebuilds it. The final checkpoint is the result: none is chosen, so nothing
# unseen (rough, steps, discrete) enters a choice (docs/2026-12-18-teacher-40-minutes.md). The
# shipped teacher is this command's (docs/2026-12-18-new-teacher-shipped.md); every student of
# make checkpoints and make dagger learnt from it. TEACHER_OUT=DIR packs it elsewhere, leaving checkpoints/rl;
# TEACHER_FLAGS adds rl-train options, e.g. TEACHER_FLAGS="--randomisation push_every=4".
TEACHER_RUN ?= runs/teacher
TEACHER_OUT ?= checkpoints/rl
TEACHER_SEED ?= 0
TEACHER_FLAGS ?=
TEACHER_ARGS = --seed $(TEACHER_SEED)$(if $(strip $(TEACHER_FLAGS)), $(strip $(TEACHER_FLAGS))) --out $(TEACHER_RUN)
teacher: $(STAMP)
	$(BIN)/birodiff rl-train $(TEACHER_ARGS)
	$(BIN)/birodiff ship --kind rl --run $(TEACHER_RUN)/latest.pt --out $(TEACHER_OUT) --overwrite \
	  --command-line "make teacher (birodiff rl-train $(TEACHER_ARGS))"

# The recipe of the shipped checkpoints: demos of both teachers in the training cells (Table I:
# flat and 5.7/10.2 deg slopes at 0.3 and 1.0 m/s, both teachers in every cell), the MPC's starting
# from rest on the foot the RL teacher's demos lift first (the shipped teacher's: the right;
# docs/2026-12-17-curriculum-student.md), merged with checks, then the four trainings (measured on
# the 2-core AMD EPYC: data 5 min and mpc-only 13 on 2026-12-17; merged 21 min, rl-only 8, bc 15 on
# 2026-12-18). RL_TEACHER=CKPT records the RL demos with another teacher than the shipped one (e.g.
# make teacher's TEACHER_OUT), best with DATA=DIR beside the shipped data.
DATA ?= runs/data
RUNS ?= runs/train
RL_TEACHER ?=
CELLS := --episode-s 5 --steps 25000 --seed
data: $(STAMP)
	rm -f $(DATA)/merged.h5
	$(BIN)/birodiff rl-demos$(if $(RL_TEACHER), --checkpoint $(RL_TEACHER)) --terrains flat,slope:deg=5.7,slope:deg=10.2 \
	  --speeds 0.3,1.0 --action-noise 0.05 --envs 16 $(CELLS) 10 --out $(DATA)/rl.h5 --overwrite
	$(BIN)/birodiff mpc-demos --first-swing-of $(DATA)/rl.h5 --terrains flat,slope:deg=5.7,slope:deg=10.2 \
	  --speeds 0.3,1.0 --action-noise 0.03 --envs 8 $(CELLS) 0 --out $(DATA)/mpc.h5 --overwrite
	$(BIN)/birodiff merge $(DATA)/rl.h5 $(DATA)/mpc.h5 -o $(DATA)/merged.h5 --overwrite
# The jobs below that read the demos make them (as `make data`) only when the merged file is missing
# or older than the RL teacher that records them (RL_TEACHER, the shipped one by default); otherwise
# they use it as it is. After a change to the demos' recipe or the MPC teacher, run `make data`
# first. (`make data` removes the merged file first and merge writes it last, atomically: a `make
# data` stopped on the way leaves no merged file, so the jobs below make the demos again rather than
# train on a stale merge.)
DEMOS := $(DATA)/merged.h5
$(DEMOS): $(or $(RL_TEACHER),checkpoints/rl/policy.pt) | $(STAMP)
	@$(MAKE) --no-print-directory data

TRAIN := --epochs 150 --lr 1e-3 --seed 0
# NET=KEY=VALUE,... trains the three diffusion students with other network sizes (`train --net`; the
# BC baseline keeps its own) and ships them in place of the paper-size ones, e.g.
# NET=latent_hidden=128,latent_dim=128, the wider latent of docs/2026-12-21-wider-latent-student.md.
# Empty: the paper's sizes, the shipped checkpoints' recipe.
NET ?=
NET_ARGS = $(if $(strip $(NET)), --net $(strip $(NET)))
# Train one model and ship it with the exact command in its manifest: $(1) name, $(2) data options,
# $(3) ship options. `ship` first runs the start-up check (10 robots x 3 s on flat at 0.3 and 1 m/s)
# and refuses a policy that falls; the BC baseline is shipped with its falls recorded, as a baseline.
# `train --continue --overwrite`: a training killed on the way goes on from its last save (to the
# same weights), a finished one of the same recipe is kept, one of another recipe is trained again.
train_and_ship = $(BIN)/birodiff train $(2) $(TRAIN) --out $(RUNS)/$(1) --continue --overwrite && \
  $(BIN)/birodiff ship --run $(RUNS)/$(1) --out checkpoints/$(1) --overwrite $(3) \
    --command-line "make checkpoints (birodiff train $(2) $(TRAIN) --out $(RUNS)/$(1))"
checkpoints: $(DEMOS) | $(STAMP)
	$(call train_and_ship,diffusion_merged,--data $(DATA)/merged.h5$(NET_ARGS))
	$(call train_and_ship,diffusion_rl,--data $(DATA)/rl.h5$(NET_ARGS))
	$(call train_and_ship,diffusion_mpc,--data $(DATA)/mpc.h5$(NET_ARGS))
	$(call train_and_ship,bc_merged,--kind bc --data $(DATA)/merged.h5,--startup-max-falls 10)

# The robustness recipe (docs/2026-12-16-dagger-recipe.md, docs/2026-12-18-push-recovery.md): DAgger
# rounds from the shipped merged-data student while the shipped RL teacher labels every state
# visited, each aggregate fine-tuned with noisy observations and clean labels (the `birodiff dagger`
# defaults): three under every perturbation of the env at once on the training cells, shipped as
# diffusion_dagger, then two push rounds at 0.3 m/s (pushes every 2 s, observation noise), where it
# still falls, shipped as diffusion_dagger_push; each after the start-up check. Then the robustness
# table beside the teacher and the student they started from. The rounds took 47 min here (2-core
# AMD EPYC, 2026-12-18: 31 for the three, 16 for the push rounds; 61 with tests beside them on
# 2026-12-20); the table of four controllers 23 min.
SEED ?= 0
DAGGER_CMD = birodiff dagger --student checkpoints/diffusion_merged/policy.pt --teacher rl --demos $(DATA)/merged.h5 \
  --push-rounds 2 --seed $(SEED) --out runs/dagger_s$(SEED)
# Then two rounds from round 5's student and aggregate, in 3 s episodes from rest at both speeds with
# the student alone acting: one under 2 control steps of action delay, where diffusion_dagger_push still
# fell at the start of every cell, one under every perturbation at once (pushes every 1.5 s), 31 min
# here; then 60 more epochs on the last aggregate (24 min), shipped as diffusion_dagger_delay
# (docs/2026-12-20-rebuild-and-delay-rounds.md).
ALL_PERTURB = obs_noise=1,push=0.5,push_every=1.5,delay=1:2,mass=-0.123:0.123,friction=0.4:1.5
DAGGER_DELAY_CMD = birodiff dagger --student runs/dagger_s$(SEED)/rounds/5/train/latest.pt --teacher rl \
  --demos runs/dagger_s$(SEED)/rounds/5/aggregate.h5 --rounds 1 --beta0 0 --perturb delay=2 --push-rounds 1 \
  --push-perturb $(ALL_PERTURB) --push-speeds 0.3,1 --episode-s 3 --seed $(SEED) --out runs/dagger_delay_s$(SEED)
CONSOLIDATE_CMD = birodiff train --init runs/dagger_delay_s$(SEED)/rounds/2/train/latest.pt \
  --data runs/dagger_delay_s$(SEED)/rounds/2/aggregate.h5 --epochs 60 --lr 3e-4 --obs-noise 1 --seed $(SEED) \
  --out runs/consolidate_s$(SEED)
dagger: $(DEMOS) | $(STAMP)
	$(BIN)/$(DAGGER_CMD)
	$(BIN)/birodiff ship --run runs/dagger_s$(SEED)/rounds/3/train/latest.pt --out checkpoints/diffusion_dagger \
	  --overwrite --command-line "make dagger ($(DAGGER_CMD); round 3)"
	$(BIN)/birodiff ship --run runs/dagger_s$(SEED)/rounds/5/train/latest.pt --out checkpoints/diffusion_dagger_push \
	  --overwrite --command-line "make dagger ($(DAGGER_CMD); round 5)"
	$(BIN)/$(DAGGER_DELAY_CMD)
	$(BIN)/$(CONSOLIDATE_CMD) --overwrite
	$(BIN)/birodiff ship --run runs/consolidate_s$(SEED)/latest.pt --out checkpoints/diffusion_dagger_delay --overwrite \
	  --command-line "make dagger ($(DAGGER_CMD); then $(DAGGER_DELAY_CMD); then $(CONSOLIDATE_CMD))"
	$(BIN)/birodiff robustness --controller rl --controller diffusion --controller diffusion_dagger \
	  --controller diffusion_dagger_push --controller diffusion_dagger_delay --episodes 10 --duration 30 --workers 2 \
	  --out runs/robustness --resume

# The three-seed study of that recipe (make checkpoints' merged-data training, then make dagger's
# rounds, each with --seed s; seed 0 is the shipped pair's recipe): both stages of every seed on the
# paper's evaluation set with the slope sweep, 10 x 60 s per cell after the start-up check, and per
# cell the minimum and mean over seeds (runs/seed_study/seeds.md). A killed study continues where it
# stopped; one seed of the three-round recipe took 75-90 min here (training 23-30, DAgger 30-35,
# evaluation 16-30; docs/2026-12-18-recipe-seed-study.md). It studies diffusion_dagger's three rounds;
# SEED_STUDY_FLAGS=--push-rounds=2 studies diffusion_dagger_push's five instead (the push rounds took 16 min).
# SEEDS=1,2 SEED_STUDY_FLAGS="--push-rounds=2 --known 0:docs/results/table/results.json:student=diffusion,dagger=diffusion_dagger_push"
# reads seed 0 (the shipped pair) from make table's results instead of training it again; on the
# teacher of make teacher one such seed took 75-85 min (training 21-29, five DAgger rounds 36-40,
# evaluation 16 with --workers 2 added to the flags; docs/2026-12-18-seed-study-new-teacher.md).
# SEED_STUDY_FLAGS adds --delay-stage for make dagger's last stage (diffusion_dagger_delay's), with
# delay=diffusion_dagger_delay in --known's names. With "--push-rounds=2 --delay-stage --workers 2"
# seeds 1 and 2 side by side took here: trainings 52 min, five rounds 94, of the delay stages the
# consolidations 49 (the rest not timed in one piece), six stage evaluations 69
# (docs/2026-12-20-seed-study-delay-stage.md).
SEEDS ?= 0,1,2
seed-study: $(DEMOS) | $(STAMP)
	$(BIN)/birodiff seed-study --data $(DATA)/merged.h5 --seeds $(SEEDS) --epochs 150 --lr 1e-3 --dagger \
	  $(SEED_STUDY_FLAGS) --out runs/seed_study

# Then the robustness table (every perturbation row, 10 x 30 s per training cell) of each studied
# seed's last stage (delay, with --delay-stage) beside the teacher in the same run.
comma := ,
SEED_STAGE ?= delay/consolidate/latest.pt
seed-robustness: $(STAMP)
	$(BIN)/birodiff robustness --controller rl \
	  $(foreach s,$(subst $(comma), ,$(SEEDS)),--controller diffusion:runs/seed_study/seed_$(s)/$(SEED_STAGE)) \
	  --episodes 10 --duration 30 --workers 2 --out runs/seed_study/robustness --resume

# The results table of the README (docs/results/): the nine controllers on the paper's evaluation set,
# and the GIFs (make gifs). The long evaluations here and above run with --resume: a stopped one
# continues from its cell journal (OUT/cells.jsonl), and a cell whose checkpoint or protocol changed
# runs again.
# 10 episodes x 60 s per cell (seeds 0-9); 44 min for eight on the 2-core AMD EPYC of 2026-12-18
# (as two runs: the six that depend on the RL teacher 32 min, diffusion_mpc and mpc 12), and 12 min
# for diffusion_dagger_delay alone on 2026-12-20.
EPISODES ?= 10
CONTROLLERS := --controller diffusion --controller diffusion_dagger --controller diffusion_dagger_push \
  --controller diffusion_dagger_delay --controller diffusion_rl --controller diffusion_mpc --controller bc \
  --controller rl --controller mpc
TABLE_OUT ?= docs/results/table
table: $(STAMP)
	$(BIN)/birodiff eval $(CONTROLLERS) --terrains flat,slope:deg=5.7,slope:deg=10.2,$(TERRAINS_UNSEEN) \
	  --speeds 0.3,1.0 --episodes $(EPISODES) --duration 60 --sweep slope:deg=12..24:2 --out $(TABLE_OUT) --resume
gifs: $(STAMP)
	$(BIN)/birodiff eval --controller diffusion_dagger_delay --terrains $(TERRAINS) --speeds 1.0 --episodes 1 \
	  --duration 6 --video gif --out docs/results/gifs --overwrite
TERRAINS_UNSEEN := rough,rough_slope,steps,discrete

# The action-chunk study (docs/2026-12-16-action-chunks.md): per (H, k) of CHUNKS a seed study of
# seed 0 (make checkpoints' training on the merged data; for those of DAGGER_CHUNKS then make dagger's
# whole recipe: three rounds under every perturbation, two push rounds, the delay stage), each stage
# evaluated with DDPM-60 on the paper set with its slope sweep (10 x 60 s per cell, start-up check)
# in its study folder. Then every chunk stage with DDIM-10, the last stage of DAGGER_CHUNKS resampled
# every step (`?execute=1`, the (H, 1) policy of the same network) with both samplers and with
# DDIM-10 at eta 1 (ancestral) executing k and 1, and diffusion_dagger_delay with DDIM-10 at eta 0
# and 1, reported with make table's results (every single-step row with DDPM-60, not run again); the
# pushes and all perturbations beside the teacher and diffusion_dagger_delay; the sampler's cost per
# control step. A killed study continues: trainings,
# DAgger rounds, stage evaluations and the evaluations' finished cells are kept.
CHUNKS ?= 4x2 8x4 16x8
DAGGER_CHUNKS ?= 4x2
CHUNK_RUNS ?= runs/chunks
hk_study = $(CHUNK_RUNS)/h$(subst x,_k,$(1))
hk_dir = $(call hk_study,$(1))/seed_0
hk_final = $(call hk_dir,$(1))/delay/consolidate/latest.pt
chunk_stages = $(call hk_dir,$(1))/best.pt $(if $(filter $(1),$(DAGGER_CHUNKS)),\
  $(call hk_dir,$(1))/dagger/rounds/5/train/latest.pt $(call hk_final,$(1)))
DDIM10 = sampler=ddim&steps=10
DDIM10_ETA1 = $(DDIM10)&eta=1
CHUNK_VARIANTS = $(foreach hk,$(CHUNKS),$(foreach c,$(call chunk_stages,$(hk)),--controller "diffusion:$(c)?$(DDIM10)")) \
  $(foreach hk,$(DAGGER_CHUNKS),--controller "diffusion:$(call hk_final,$(hk))?execute=1" \
    --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10)&execute=1" \
    --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10_ETA1)&execute=1" \
    --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10_ETA1)") \
  --controller "diffusion_dagger_delay?$(DDIM10)" --controller "diffusion_dagger_delay?$(DDIM10_ETA1)"
CHUNK_PUSHED = $(foreach hk,$(DAGGER_CHUNKS),--controller diffusion:$(call hk_final,$(hk)) \
  --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10)" --controller "diffusion:$(call hk_final,$(hk))?execute=1" \
  --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10_ETA1)")
chunks: $(DEMOS) | $(STAMP)
	for hk in $(CHUNKS); do h=$${hk%x*}; k=$${hk#*x}; \
	  recipe=$$(case " $(DAGGER_CHUNKS) " in *" $$hk "*) echo --dagger --push-rounds=2 --delay-stage;; esac); \
	  $(BIN)/birodiff seed-study --data $(DATA)/merged.h5 --seeds 0 --epochs 150 --lr 1e-3 --horizon $$h \
	    --execute $$k $$recipe --workers 2 --out $(CHUNK_RUNS)/h$${h}_k$$k || exit 1; done
	$(BIN)/birodiff eval $(CHUNK_VARIANTS) --terrains paper --episodes 10 --duration 60 --workers 2 \
	  --out $(CHUNK_RUNS)/variants --resume
	$(BIN)/birodiff report $(TABLE_OUT)/results.json $(foreach hk,$(CHUNKS),$(call hk_study,$(hk))/eval/results.json) \
	  $(CHUNK_RUNS)/variants/results.json --out $(CHUNK_RUNS)/eval
	$(BIN)/birodiff robustness --controller rl --controller diffusion_dagger_delay $(CHUNK_PUSHED) \
	  --perturbations none,push,all --episodes 10 --duration 30 --workers 2 --out $(CHUNK_RUNS)/robustness --resume
	$(BIN)/birodiff bench sampler --json > $(CHUNK_RUNS)/sampler.json.tmp && mv $(CHUNK_RUNS)/sampler.json.tmp $(CHUNK_RUNS)/sampler.json

.PHONY: install demo test test-fast teacher dagger data checkpoints seed-study seed-robustness table gifs chunks
