#!/usr/bin/env bash
# The GPU numbers that benchmarks/RESULTS.md still lacks, one part per device call (carry .whl, filled by
#   bash ../shared/device/wheels.sh jaxlie==1.5.0 jax-dataclasses tyro==1.0.17 docstring-parser typeguard shtab rich \
#     markdown-it-py mdurl pygments typing-extensions tensorboardx==2.6.5 protobuf imageio==2.38.2
# : the image lacks those pure-Python packages, and without them every benchmark fails at import).
#   curve:  the env curve 1024-65536 against its raw ceiling in one process, so that no other benchmark compiles
#           (and autotunes kernels on the card) while one is timed, as happened beside six others on 2026-12-21
#   euler:  the same at batch 32768 and 65536 with the Euler integrator: the full env where physics costs least
#   default: `python train.py` as a user runs it, alone on the card
#   seed1:   the same with --train.seed 1: a second set of four seeds for the time to solve task 1
#   anatomy: the step anatomy of task 1 at batch 32768, RK4 then Euler (half the limit each): where the Euler step goes
#   scaled: a learning run with 4x the default's envs, episodes and updates (the same epochs), the candidate GPU default
#   stall:  task 1 of four variants side by side, 8 seeds each (no saturation penalty; none and a 6-epoch warm-up;
#           none and actor step 3e-4; the default, penalty 1): which keeps every seed from stalling; their metrics.csv
#   kernels: Euler at batch 32768: the step anatomy, the env curve (32768, 65536), and the control period's ops by
#           source line with command buffers off (a third of the limit each): where the controller's time goes
#   versus:  Euler at batch 32768: the step anatomy, then the env at 32768 against its ceiling, each first for the package
#            copied with models/ into .before/ (carry .before; PYTHONPATH puts it first; it finds its MJCF beside it),
#            then the tree's (a quarter of the limit each): a change against its parent on one card in one call
#   versus-default: `python train.py` (the default) for the package copied with models/ into .before/, then for the
#            tree's, each from its own empty compilation cache (half the limit each): a change to the training loop
#            against its parent, start to exit, on one card in one call
#   reset:   Euler: the step anatomy at 32768 (both whole steps), then the env at 32768 and 65536 against its ceiling,
#            first as jit(vmap(env.step)), then as env.step_batch (a third of the limit each): what building fresh
#            episodes only for the envs that finished saves, on one card in one call
#   learner: the learner at minibatch 256-8192 against its bare-MLP ceiling (both forms of the actor phase), then the
#            kernel profiles (command buffers off) of td3.update in both forms and of the bare update at 256 (a
#            quarter of the limit each): how many kernels an update launches and where its device time goes
#   epochkernels: the kernel profiles (command buffers off) of the default config's task-1 epoch, then of its task-2
#            epoch (half the limit each; one profiled call each, as two did not fit in 280 s): where one whole
#            epoch's device time goes, by source file and line
#   guided:  `python train.py --preset guided`, the CPU analog's task-2 recipe (40 demo epochs of the detour, its
#            labels on every row at BETA 2, k_o4 = 100, 4,000 task-2 episodes: 157 epochs): what it reaches at scale
#            (about 400 s on an H200 from a cold cache, so eval.py does not fit in the same call)
#   guided-beyond: the same with --env.task.box-beyond-ee (the debris out in front of the arm, not between its links
#            and the spacecraft: the scenes where the detour alone captures 90-91%) and 512 placement candidates (with
#            128, 1.2% of such resets find no valid placement), in /tmp/guided-beyond
#   guided-line: guided-beyond with the straight line through the shield as task 2's teacher
#            (--train.task2-teacher shielded_line), in /tmp/guided-line
#   guided-shielded: guided-line with every task-2 action of training through the shield (--env.shield), in
#            /tmp/guided-shielded
#   guided-reach: guided-line with the manipulability spin in the teacher (--train.task2-teacher shielded_reach), in
#            /tmp/guided-reach
#   guided-reach-shielded: guided-reach with every task-2 action of training through the shield (--env.shield), in
#            /tmp/guided-reach-shielded
#   shielded-seed1: `python train.py --preset shielded-behind --train.seed 1` (guided-reach-shielded's config, four
#            other seeds), in /tmp/shielded-seed1
#   shielded-paper-scenes: `python train.py --preset shielded-behind --env.task.no-box-beyond-ee` (the recipe on all
#            behind scenes, the debris anywhere that family places it), in /tmp/shielded-paper-scenes
#   guided-eval: eval.py on the last checkpoint of the newest of /tmp/guided, /tmp/guided-* and /tmp/shielded-*,
#            without and with the shield (128 episodes a seed, half the limit each; 130-175 s each on an H200), or for
#            a run trained through the shield (and so evaluated through it) 256 episodes a seed without noise, then 128
#            with training's exploration noise (0.1): the next call on the machine that ran one of those parts
#   variants: research/teacher_variants.py, 64 detour settings on the 256 first task-2 scenes of seed 0 with the
#            selecting teacher over the first 16 (every 10 steps, rollouts of 40; two thirds of the limit), then the 64
#            on seed 1's (a third; per-scene outcomes as variants_seedS.npz): what the best of K settings reaches
#   epoch:   the epoch profile of the default config (its pieces also from the carry after one epoch), then the
#            learner at minibatch 256 against its bare-MLP ceiling (two thirds and a third of the limit)
# Usage on the device:  bash research/gpu_call.sh PART [SECONDS]   (PART one of $parts below; limit for the part: 520)
# The part's log (for default, seed1, scaled and the guided training parts also the run's metrics.csv, summary.json,
# time_to_solve.png and task2_success.png, as PART_FILE) comes back in $OUT;
# the table lines are printed.
set -u
parts="curve|euler|default|seed1|anatomy|scaled|stall|kernels|versus|versus-default|reset|learner|epochkernels|guided|guided-beyond|guided-line|guided-shielded|guided-reach|guided-reach-shielded|shielded-seed1|shielded-paper-scenes|guided-eval|variants|epoch"
part=${1:?usage: gpu_call.sh $parts [SECONDS]}
limit=${2:-520}
[[ $part != *"|"* && "|$parts|" == *"|$part|"* ]] || { echo "gpu_call.sh: unknown part '$part' (one of $parts)"; exit 2; }
nvidia-smi --query-gpu=name,memory.total --format=csv
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target .site .whl/*.whl || exit
export PYTHONPATH=$PWD/.site:$PWD PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
out=${OUT:-/tmp}
case $part in
  curve) timeout "$limit" python -m benchmarks.env_throughput --batch 1024 8192 16384 32768 65536 --steps 5 \
           >"$out/curve.log" 2>&1 ;;
  euler) timeout "$limit" python -m benchmarks.env_throughput --integrator euler --batch 32768 65536 --steps 5 \
           >"$out/euler.log" 2>&1 ;;
  default) timeout "$limit" python train.py --out /tmp/default --force >"$out/default.log" 2>&1 ;;
  seed1) timeout "$limit" python train.py --train.seed 1 --out /tmp/seed1 --force >"$out/seed1.log" 2>&1 ;;
  anatomy) for integrator in rk4 euler; do
             timeout $((limit / 2)) python -m benchmarks.step_anatomy --batch 32768 --integrator $integrator
           done >"$out/anatomy.log" 2>&1 ;;
  kernels) { timeout $((limit / 3)) python -m benchmarks.step_anatomy --batch 32768 --integrator euler
             timeout $((limit / 3)) python -m benchmarks.env_throughput --integrator euler --batch 32768 65536 --steps 5
             XLA_FLAGS=--xla_gpu_enable_command_buffer= timeout $((limit / 3)) python -m benchmarks.kernel_profile \
               --batch 32768 --integrator euler --piece "control period"
           } >"$out/kernels.log" 2>&1 ;;
  versus) [ -d .before/mjx_debris ] && [ -d .before/models ] || { echo "versus: no .before/mjx_debris or .before/models"; exit 2; }
          for what in step_anatomy env_throughput; do
            for tree in .before .; do
              echo "== $what, package of $tree"
              args="--batch 32768 --integrator euler"
              [ $what = env_throughput ] && args="--integrator euler --batch 32768 --steps 5"
              PYTHONPATH=$PWD/$tree:$PYTHONPATH timeout $((limit / 4)) python -P -c \
                "import mjx_debris, runpy, sys; print(mjx_debris.__file__); sys.argv[0] = '$what'; \
                 runpy.run_module('benchmarks.$what', run_name='__main__')" $args
            done
          done >"$out/versus.log" 2>&1 ;;
  versus-default) [ -d .before/mjx_debris ] && [ -d .before/models ] || { echo "versus-default: no .before/mjx_debris or .before/models"; exit 2; }
                  for tree in .before .; do
                    name=${tree#.}; name=${name:-tree}
                    echo "== python train.py, package of $tree, empty compilation cache"
                    rm -rf "/tmp/cache_$name" "/tmp/default_$name"
                    PYTHONPATH=$PWD/$tree:$PYTHONPATH JAX_COMPILATION_CACHE_DIR="/tmp/cache_$name" \
                      timeout $((limit / 2)) python -P -c "import mjx_debris, runpy, sys; print(mjx_debris.__file__); \
                        sys.argv[0] = 'train.py'; runpy.run_path('train.py', run_name='__main__')" \
                      --out "/tmp/default_$name" --force
                    for f in metrics.csv summary.json; do cp "/tmp/default_$name/$f" "$out/versus-default_${name}_$f"; done
                  done >"$out/versus-default.log" 2>&1 ;;
  reset) { timeout $((limit / 3)) python -m benchmarks.step_anatomy --batch 32768 --integrator euler
           for form in --per-instance ""; do
             timeout $((limit / 3)) python -m benchmarks.env_throughput --integrator euler --batch 32768 65536 --steps 5 $form
           done
         } >"$out/reset.log" 2>&1 ;;
  learner) { timeout $((limit / 4)) python -m benchmarks.learner_throughput --batch 256 1024 4096 8192 --task 2
             for piece in "td3.update blocks" "td3.update cond" "bare update"; do
               XLA_FLAGS=--xla_gpu_enable_command_buffer= timeout $((limit / 4)) python -m benchmarks.kernel_profile \
                 --piece "$piece" --batch 256 --task 2 --top 25
             done
           } >"$out/learner.log" 2>&1 ;;
  epochkernels) for task in 1 2; do
                  XLA_FLAGS=--xla_gpu_enable_command_buffer= timeout $((limit / 2)) python -m benchmarks.kernel_profile \
                    --piece epoch --task $task --top 40 --calls 1
                done >"$out/epochkernels.log" 2>&1 ;;
  guided|guided-beyond|guided-line|guided-shielded|guided-reach|guided-reach-shielded|shielded-seed1|shielded-paper-scenes)
    beyond="--env.task.box-beyond-ee --env.task.candidates 512"
    preset=guided
    case $part in
      guided) flags="" ;;
      guided-beyond) flags="$beyond" ;;
      guided-line) flags="$beyond --train.task2-teacher shielded_line" ;;
      guided-shielded) flags="$beyond --train.task2-teacher shielded_line --env.shield" ;;
      guided-reach) flags="$beyond --train.task2-teacher shielded_reach" ;;
      guided-reach-shielded) flags="$beyond --train.task2-teacher shielded_reach --env.shield" ;;
      shielded-seed1) preset=shielded-behind flags="--train.seed 1" ;;
      shielded-paper-scenes) preset=shielded-behind flags="--env.task.no-box-beyond-ee" ;;
    esac
    timeout "$limit" python train.py --preset $preset $flags --out "/tmp/$part" --force >"$out/$part.log" 2>&1 ;;
  guided-eval) run=$(ls -1td /tmp/guided /tmp/guided-* /tmp/shielded-* 2>/dev/null | head -1)  # the newest guided run
               [ -n "$run" ] && [ -d "$run/checkpoints" ] || { echo "guided-eval: no run of a guided training part here (run one first, on this machine)"; exit 2; }
               if grep -q '"shield": true' "$run/config.json"; then  # trained through the shield: no noise, and training's
                 evals=("--episodes 256" "--episodes 128 --noise 0.1")
               else
                 evals=("--episodes 128" "--episodes 128 --shield")
               fi
               for flags in "${evals[@]}"; do
                 echo "== eval.py $run $flags"
                 timeout $((limit / ${#evals[@]})) python eval.py "$run" $flags
               done >"$out/guided-eval.log" 2>&1 ;;
  variants) { timeout $((limit * 2 / 3)) python -m research.teacher_variants --envs 256 --seed 0 --variants 64 \
                --select-every 10 --horizon 40 --select 16 --save "$out/variants_seed0.npz"
              timeout $((limit / 3)) python -m research.teacher_variants --envs 256 --seed 1 --variants 64 \
                --save "$out/variants_seed1.npz"
            } >"$out/variants.log" 2>&1 ;;
  epoch) { timeout $((limit * 2 / 3)) python -m benchmarks.epoch_profile --epochs 3
           timeout $((limit / 3)) python -m benchmarks.learner_throughput --batch 256 --task 2
         } >"$out/epoch.log" 2>&1 ;;
  scaled) timeout "$limit" python train.py --num-envs 1024 --train.task1-episodes 6000 --train.task2-episodes 1600 \
            --train.updates-per-epoch 2560 --out /tmp/scaled --force >"$out/scaled.log" 2>&1 ;;
  stall) off="--td3.saturation-penalty 0" names=""
         for v in "base $off" "warmup $off --train.warmup-epochs 6" "lr $off --td3.actor-lr 3e-4" "sat"; do
           set -- $v
           name=$1; shift
           names="$names $name"
           timeout "$limit" python train.py --train.seeds 8 --train.task2-episodes 256 "$@" --force \
             --out "/tmp/stall_$name" \
             >"$out/stall_$name.log" 2>&1 &
         done
         wait
         for name in $names; do cp "/tmp/stall_$name/metrics.csv" "$out/stall_$name.csv"; done
         cat "$out"/stall_*.log >"$out/stall.log" ;;
esac
echo "exit $? at $(date +%T)"
case $part in
  default|seed1|scaled|guided|guided-beyond|guided-line|guided-shielded|guided-reach|guided-reach-shielded|shielded-seed1|shielded-paper-scenes) for f in metrics.csv summary.json time_to_solve.png task2_success.png; do
                                 cp "/tmp/$part/$f" "$out/${part}_$f" 2>/dev/null
                               done ;;
esac
grep -h -v -i -E 'warp|^[WIE][0-9]{4}|slow_operation|^\*+$|Very slow|^$' "$out/$part.log" | tail -40
