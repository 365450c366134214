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
	$(BIN)/birodiff eval --controller diffusion_dagger --controller diffusion --controller rl --controller mpc \
	  --controller bc --terrains $(TERRAINS) --speeds 0.3,1.0 --episodes 2 --duration 10 --out $(OUT) --overwrite
	$(BIN)/birodiff eval --controller diffusion_dagger --terrains $(TERRAINS) --speeds 1.0 --episodes 1 \
	  --duration 10 --video gif --out $(OUT)/gifs --overwrite

test: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/pytest

# The suite without the closed-loop walks of shipped checkpoints and the wheel test (3.5 min alone on
# the 2-core AMD EPYC, family 26, of 2026-12-24; make test 6 min there).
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
# $(1): the make target, $(2): rl-train's arguments, $(3): its run folder, $(4): the shipped folder
define train_teacher
	$(BIN)/birodiff rl-train $(2)
	$(BIN)/birodiff ship --kind rl --run $(3)/latest.pt --out $(4) --overwrite \
	  --command-line "make $(1) (birodiff rl-train $(2))"
endef
teacher: $(STAMP)
	$(call train_teacher,teacher,$(TEACHER_ARGS),$(TEACHER_RUN),$(TEACHER_OUT))

# The push-recovery teacher, the labeller of make dagger's push rounds (checkpoints/rl_push): make
# teacher's recipe pushed every 4 s in place of 7 (49 min on the 2-core AMD EPYC of 2026-12-21). The
# shipped one is this command's, seed 0 (docs/2026-12-21-teacher-push-every-4.md,
# docs/2026-12-25-push-teacher-labels.md); it walks rough ground at 1 m/s less often than the teacher,
# so it labels only the push rounds (0.3 m/s, the training cells).
PUSH_TEACHER_RUN ?= runs/teacher_push
PUSH_TEACHER_ARGS = --seed $(TEACHER_SEED) --randomisation push_every=4 --out $(PUSH_TEACHER_RUN)
push-teacher: $(STAMP)
	$(call train_teacher,push-teacher,$(PUSH_TEACHER_ARGS),$(PUSH_TEACHER_RUN),checkpoints/rl_push)

# The recipe of the shipped checkpoints: demos of both teachers in the training cells (Table I:
# flat and 5.7/10.2 deg slopes at 0.3 and 1.0 m/s, both teachers in every cell), the MPC's starting
# from rest on the foot the RL teacher's demos lift first (the shipped teacher's: the right;
# docs/2026-12-17-curriculum-student.md), merged with checks, then the four trainings (measured on
# the older 2-core AMD EPYC: data 5 min on 2026-12-17, bc 15 on 2026-12-18; on the newer EPYC of
# 2026-12-24, with the wider latent: data 1 min, merged 18, rl-only 6, mpc-only 6). RL_TEACHER=CKPT
# records the RL demos with another teacher than the shipped one (e.g. make teacher's TEACHER_OUT),
# best with DATA=DIR beside the shipped data.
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
# The three diffusion students' network (`train --net`; the BC baseline keeps its own): the paper's
# with a wider latent MLP (128 hidden, 128-d latent; docs/2026-12-21-wider-latent-student.md), the
# shipped checkpoints' recipe. NET= trains the paper's sizes; NET=KEY=VALUE,... others.
NET ?= latent_hidden=128,latent_dim=128
NET_ARGS = $(if $(strip $(NET)), --net $(strip $(NET)))
MERGED_DATA = --data $(DATA)/merged.h5$(NET_ARGS)
# Train one model and ship it with the exact command in its manifest: $(1) name, $(2) data options,
# $(3) ship options. `ship` first runs the start-up check (10 robots x 3 s on flat at 0.3 and 1 m/s)
# and refuses a policy that falls; the BC baseline is shipped with its falls recorded, as a baseline.
# `train --continue --overwrite`: a training killed on the way goes on from its last save (to the
# same weights), a finished one of the same recipe is kept, one of another recipe is trained again.
train_run = $(BIN)/birodiff train $(2) $(TRAIN) --out $(RUNS)/$(1) --continue --overwrite
train_and_ship = $(call train_run,$(1),$(2)) && \
  $(BIN)/birodiff ship --run $(RUNS)/$(1) --out checkpoints/$(1) --overwrite $(3) \
    --command-line "make checkpoints (birodiff train $(2) $(TRAIN) --out $(RUNS)/$(1))"
checkpoints: $(DEMOS) | $(STAMP)
	$(call train_and_ship,diffusion_merged,$(MERGED_DATA))
	$(call train_and_ship,diffusion_rl,--data $(DATA)/rl.h5$(NET_ARGS))
	$(call train_and_ship,diffusion_mpc,--data $(DATA)/mpc.h5$(NET_ARGS))
	$(call train_and_ship,bc_merged,--kind bc --data $(DATA)/merged.h5,--startup-max-falls 10)

# The robustness recipe, `birodiff dagger`'s defaults (docs/2026-12-24-wide-recipe-shipped.md): DAgger
# rounds from the shipped merged-data student (STUDENT: checkpoints/diffusion_merged, which make
# checkpoints ships) while the shipped RL teacher labels every state visited: three under every
# perturbation of the env at once on the training cells, two at 0.3 m/s pushed every 2 s with
# observation noise (labelled by the push-recovery teacher rl_push, make push-teacher;
# docs/2026-12-25-push-teacher-labels.md), each aggregate fine-tuned on clean observations; then 30
# epochs on the last aggregate with observation noise at the env's scale, labelled with the teacher's
# response to it (docs/2026-12-24-teacher-labels-recipe.md), shipped as diffusion_dagger after the
# start-up check. Then the robustness table beside the teacher and the student it started from. With
# the committed checkpoints and make data's demos it rebuilds the shipped diffusion_dagger bit for bit
# (44 min for the rounds and consolidation on the 2-core AMD EPYC, family 26, of 2026-12-25;
# docs/2026-12-25-labeller-noise-labels.md); the robustness table took 8 min there on 2026-12-24.
# STUDENT=$(RUNS)/diffusion_merged/best.pt starts from make checkpoints' run itself (its raw weights
# fine-tuned, not the shipped EMA ones: another chain).
SEED ?= 0
STUDENT ?= checkpoints/diffusion_merged/policy.pt
DAGGER_CMD = birodiff dagger --student $(STUDENT) --teacher rl --demos $(DATA)/merged.h5 --seed $(SEED) \
  --out runs/dagger_s$(SEED)
dagger: $(DEMOS) | $(STAMP)
	$(BIN)/$(DAGGER_CMD)
	$(BIN)/birodiff ship --run runs/dagger_s$(SEED)/rounds/5/consolidate/latest.pt --out checkpoints/diffusion_dagger \
	  --overwrite --command-line "make dagger ($(DAGGER_CMD))"
	$(BIN)/birodiff robustness --controller rl --controller diffusion --controller diffusion_dagger \
	  --episodes 10 --duration 30 --workers 2 --out runs/robustness --resume

# The three-seed study of that recipe (make checkpoints' merged-data training, then make dagger's
# rounds and consolidation, each with --seed s; seed 0 is the shipped pair's recipe): both stages of
# every seed on the paper's evaluation set with the slope sweep, 10 x 60 s per cell after the start-up
# check, and per cell the minimum and mean over seeds (runs/seed_study/seeds.md). A killed study
# continues where it stopped. On the older EPYC one seed took about 3.5 h over two sessions with other
# jobs beside it (training 60 min, rounds and consolidation 2 h 10, evaluations 16;
# docs/2026-12-21-wider-latent-student.md).
# SEEDS=1,2 SEED_STUDY_FLAGS="--known 0:docs/results/table/results.json:student=diffusion,dagger=diffusion_dagger"
# reads seed 0 (the shipped pair) from make table's results instead of training it again.
# SEED_STUDY_FLAGS=--delay-stage studies the retired diffusion_dagger_delay's recipe instead (noisy
# rounds, no consolidation, then the delay stage; delay=NAME in --known's names, SEED_STAGE=
# delay/consolidate/latest.pt below; docs/2026-12-20-seed-study-delay-stage.md).
SEEDS ?= 0,1,2
seed-study: $(DEMOS) | $(STAMP)
	$(BIN)/birodiff seed-study --data $(DATA)/merged.h5 --seeds $(SEEDS) --epochs 150 --lr 1e-3$(NET_ARGS) --dagger \
	  --workers 2 $(SEED_STUDY_FLAGS) --out runs/seed_study

# Then the robustness table (every perturbation row, 10 x 30 s per training cell) of each studied
# seed's last stage beside the teacher in the same run.
comma := ,
SEED_STAGE ?= dagger/rounds/5/consolidate/latest.pt
seed-robustness: $(STAMP)
	$(BIN)/birodiff robustness --controller rl \
	  $(foreach s,$(subst $(comma), ,$(SEEDS)),--controller diffusion:runs/seed_study/seed_$(s)/$(SEED_STAGE)) \
	  --episodes 10 --duration 30 --workers 2 --out runs/seed_study/robustness --resume

# The results table of the README (docs/results/): the seven controllers on the paper's evaluation set,
# and the GIFs (make gifs). The long evaluations here and above run with --resume: a stopped one
# continues from its cell journal (OUT/cells.jsonl), and a cell whose checkpoint or protocol changed
# runs again.
# 10 episodes x 60 s per cell (seeds 0-9); 20 min for the seven on the 2-core AMD EPYC (family 26)
# of 2026-12-24 with the test suite beside it; 44 min for eight on the older EPYC of 2026-12-18.
EPISODES ?= 10
CONTROLLERS := --controller diffusion --controller diffusion_dagger --controller diffusion_rl \
  --controller diffusion_mpc --controller bc --controller rl --controller mpc
TABLE_OUT ?= docs/results/table
table: $(STAMP)
	$(BIN)/birodiff eval $(CONTROLLERS) --terrains flat,slope:deg=5.7,slope:deg=10.2,$(TERRAINS_UNSEEN) \
	  --speeds 0.3,1.0 --episodes $(EPISODES) --duration 60 --sweep slope:deg=12..24:2 --workers 2 --out $(TABLE_OUT) \
	  --resume
gifs: $(STAMP)
	$(BIN)/birodiff eval --controller diffusion_dagger --terrains $(TERRAINS) --speeds 1.0 --episodes 1 \
	  --duration 6 --video gif --out docs/results/gifs --overwrite
TERRAINS_UNSEEN := rough,rough_slope,steps,discrete

# The action-chunk study (docs/2026-12-16-action-chunks.md): per (H, k) of CHUNKS a seed study of
# seed 0 (make checkpoints' training on the merged data; for those of DAGGER_CHUNKS then make dagger's
# whole recipe: three rounds under every perturbation, two push rounds, and the consolidation with
# half the env's noise and clean labels, the chunk recipe measured on 2026-12-24), each stage
# evaluated with DDPM-60 on the paper set with its slope sweep (10 x 60 s per cell, start-up check)
# in its study folder. Then every chunk stage with DDIM-10, the last stage of DAGGER_CHUNKS resampled
# every step (`?execute=1`, the (H, 1) policy of the same network) with both samplers and with
# DDIM-10 at eta 1 (ancestral) executing k and 1, and diffusion_dagger with DDIM-10 at eta 0
# and 1, reported with make table's results (every single-step row with DDPM-60, not run again); the
# pushes and all perturbations beside the teacher and diffusion_dagger; the sampler's cost per
# control step (paper sizes, and NET's single-step and chunked). A killed study continues: trainings,
# DAgger rounds, stage evaluations and the evaluations' finished cells are kept.
CHUNKS ?= 4x2 8x4 16x8
DAGGER_CHUNKS ?= 4x2
CHUNK_RUNS ?= runs/chunks
hk_study = $(CHUNK_RUNS)/h$(subst x,_k,$(1))
hk_dir = $(call hk_study,$(1))/seed_0
hk_final = $(call hk_dir,$(1))/dagger/rounds/5/consolidate/latest.pt
chunk_stages = $(call hk_dir,$(1))/best.pt $(if $(filter $(1),$(DAGGER_CHUNKS)),$(call hk_final,$(1)))
DDIM10 = sampler=ddim&steps=10
DDIM10_ETA1 = $(DDIM10)&eta=1
CHUNK_VARIANTS = $(foreach hk,$(CHUNKS),$(foreach c,$(call chunk_stages,$(hk)),--controller "diffusion:$(c)?$(DDIM10)")) \
  $(foreach hk,$(DAGGER_CHUNKS),--controller "diffusion:$(call hk_final,$(hk))?execute=1" \
    --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10)&execute=1" \
    --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10_ETA1)&execute=1" \
    --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10_ETA1)") \
  --controller "diffusion_dagger?$(DDIM10)" --controller "diffusion_dagger?$(DDIM10_ETA1)"
CHUNK_PUSHED = $(foreach hk,$(DAGGER_CHUNKS),--controller diffusion:$(call hk_final,$(hk)) \
  --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10)" --controller "diffusion:$(call hk_final,$(hk))?execute=1" \
  --controller "diffusion:$(call hk_final,$(hk))?$(DDIM10_ETA1)")
chunks: $(DEMOS) | $(STAMP)
	for hk in $(CHUNKS); do h=$${hk%x*}; k=$${hk#*x}; \
	  recipe=$$(case " $(DAGGER_CHUNKS) " in *" $$hk "*) echo --dagger --consolidate-noise 0.5 --consolidate-labels clean;; esac); \
	  $(BIN)/birodiff seed-study --data $(DATA)/merged.h5 --seeds 0 --epochs 150 --lr 1e-3$(NET_ARGS) --horizon $$h \
	    --execute $$k $$recipe --workers 2 --out $(CHUNK_RUNS)/h$${h}_k$$k || exit 1; done
	$(BIN)/birodiff eval $(CHUNK_VARIANTS) --terrains paper --episodes 10 --duration 60 --workers 2 \
	  --out $(CHUNK_RUNS)/variants --resume
	$(BIN)/birodiff report $(TABLE_OUT)/results.json $(foreach hk,$(CHUNKS),$(call hk_study,$(hk))/eval/results.json) \
	  $(CHUNK_RUNS)/variants/results.json --out $(CHUNK_RUNS)/eval
	$(BIN)/birodiff robustness --controller rl --controller diffusion_dagger $(CHUNK_PUSHED) \
	  --perturbations none,push,all --episodes 10 --duration 30 --workers 2 --out $(CHUNK_RUNS)/robustness --resume
	$(BIN)/birodiff bench sampler$(NET_ARGS) --json > $(CHUNK_RUNS)/sampler.json.tmp && mv $(CHUNK_RUNS)/sampler.json.tmp $(CHUNK_RUNS)/sampler.json

.PHONY: install demo test test-fast teacher push-teacher dagger data checkpoints seed-study seed-robustness table gifs chunks
