#!/bin/bash
# Run from an empty folder with the venv active (or TUNE_PPO / PYTHON set); writes runs/, first.log, second.log, demo.log.
# A 20-trial tune-ppo study, killed (SIGKILL) mid-trial after 5 finished trials, then resumed by the same command.
T=${TUNE_PPO:-tune-ppo}
P=${PYTHON:-python}
CMD="$T --trials 20 --timesteps 2048 --evaluations 2 --set n_envs=4 --set eval_episodes=5 --storage runs/tune-ppo.db"
start=$(date +%s)
nice -n 10 $CMD > first.log 2>&1 &
pid=$!
echo "first run pid $pid" > demo.log
while kill -0 $pid 2>/dev/null; do
  sleep 2
  n=$($P -c "
import optuna, warnings
optuna.logging.set_verbosity(optuna.logging.ERROR)
try:
    s = optuna.load_study(study_name='tune-ppo', storage='sqlite:///runs/tune-ppo.db')
    t = s.get_trials(deepcopy=False)
    print(sum(x.state.name in ('COMPLETE','PRUNED') for x in t), sum(x.state.name=='RUNNING' for x in t))
except Exception:
    print(0, 0)
" 2>/dev/null)
  set -- $n
  if [ "${1:-0}" -ge 5 ] && [ "${2:-0}" -ge 1 ]; then
    kill -9 $pid; echo "killed pid $pid (SIGKILL) with $1 finished and $2 running after $(( $(date +%s) - start )) s" >> demo.log; break
  fi
done
wait $pid 2>/dev/null
echo "resuming with the same command" >> demo.log
start2=$(date +%s)
nice -n 10 $CMD > second.log 2>&1
echo "resumed run rc=$? in $(( $(date +%s) - start2 )) s" >> demo.log
