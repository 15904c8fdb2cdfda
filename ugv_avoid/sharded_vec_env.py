"""One SB3 VecEnv over several processes: `ShardedVecEnv` steps contiguous shards of the robots at once, the
first in this process and each other in a spawned worker process, and hands SB3 their concatenation.

Why: the native vector env steps all its robots in one process, so it uses one core, and the route
observation's planner runs per robot (README, "Benchmarks of the env"). Split over two processes on two
cores, train-ppo's env stepped 1.3x faster (`scripts/bench_train_env.py`; not 2x: the shards step in lock
step, so each step waits for the slower one), while SB3's updates stay in this process.

Why the result does not change: each robot's rollout depends only on its own seed schedule, never on the
other robots or on how many there are (the vector env's rollouts are the same bit for bit whatever N). So
shards of robots 0..k-1, k..n-1 give exactly the observations, rewards and infos one vector env of all n gives,
and a training run repeats bit for bit whatever the number of shards (tested). Each shard is built in its
process from a picklable factory (`functools.partial` of `ugv_avoid.sb3_vec_env.training_vec_env`), so no
env state is ever pickled.

The workers are plain `multiprocessing` processes talking over pipes, as SB3's own `SubprocVecEnv` does with
one env per process; SB3 has no vector env of vector envs, and the Ray backend (`ugv_avoid.parallel`) is for
independent jobs, not for lock-step stepping.
"""

from __future__ import annotations

import multiprocessing
import sys
import traceback
from typing import Any, Callable, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ugv_avoid.parallel import init_worker_process


def robot_shards(count: int, shards: int) -> list[range]:
    """Robots 0..count-1 in `shards` contiguous ranges of near-equal size (the first ones one larger)."""
    if not 1 <= shards <= count:
        raise ValueError(f"shards: must be in [1, {count}] for {count} robots, got {shards}")
    bounds = [count * k // shards for k in range(shards + 1)]
    return [range(a, b) for a, b in zip(bounds, bounds[1:])]


def _serve(remote, factory: Callable[[], VecEnv], path: list[str]) -> None:
    """A worker's loop: build the shard, then answer the parent's commands until "close"."""
    init_worker_process(path)
    try:
        env = factory()
        remote.send(("ok", (env.num_envs, env.observation_space, env.action_space)))
    except Exception:  # noqa: BLE001 - reported to the parent, which raises it
        remote.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            command, data = remote.recv()
        except EOFError:  # the parent is gone
            return
        try:
            if command == "close":
                env.close()
                remote.send(("ok", None))
                return
            remote.send(("ok", _run(env, command, data)))
        except Exception:  # noqa: BLE001 - reported to the parent, which raises it
            remote.send(("error", traceback.format_exc()))


def _run(env: VecEnv, command: str, data: Any) -> Any:
    if command == "step":
        env.step_async(data)
        return env.step_wait()
    if command == "reset":
        env._seeds = list(data)  # SB3's VecEnv.seed stores them here for the next reset
        return env.reset()
    if command == "get_attr":
        return env.get_attr(*data)
    if command == "set_attr":
        return env.set_attr(*data)
    if command == "env_method":
        name, args, kwargs, indices = data
        return env.env_method(name, *args, indices=indices, **kwargs)
    raise ValueError(f"unknown command {command!r}")


class ShardedVecEnv(VecEnv):
    """An SB3 VecEnv whose envs are the concatenated envs of one VecEnv per shard (see the module docstring).

    Args:
        factories: one picklable callable per shard, each building that shard's VecEnv: the first in this
            process, every other in a spawned worker process. All shards must have the same spaces.
    """

    def __init__(self, factories: Sequence[Callable[[], VecEnv]]):
        if not factories:
            raise ValueError("ShardedVecEnv: needs at least one shard")
        context = multiprocessing.get_context("spawn")  # not fork: forking after torch's threads can deadlock
        self._remotes, self._processes = [], []
        self._unanswered = [1] * (len(factories) - 1)  # each worker answers once it has built its shard
        for factory in factories[1:]:  # the workers build their shards while this process builds its own
            parent, child = context.Pipe()
            process = context.Process(target=_serve, args=(child, factory, list(sys.path)), daemon=True)
            process.start()
            child.close()
            self._remotes.append(parent)
            self._processes.append(process)
        self._closed = False
        try:
            self._local = factories[0]()
            remote_shapes = [self._receive(k) for k in range(len(self._remotes))]
        except BaseException:
            self._terminate()
            raise
        sizes = [self._local.num_envs] + [n for n, _, _ in remote_shapes]
        for index, (_, observation_space, action_space) in enumerate(remote_shapes, start=1):
            if observation_space != self._local.observation_space or action_space != self._local.action_space:
                self._terminate()
                raise ValueError(f"ShardedVecEnv: shard {index}'s spaces differ from shard 0's")
        self._starts = np.cumsum([0] + sizes)
        super().__init__(int(self._starts[-1]), self._local.observation_space, self._local.action_space)
        self._actions: np.ndarray | None = None

    @property
    def shards(self) -> int:
        return 1 + len(self._remotes)

    # -- talking to the workers -----------------------------------------------------------------------------
    def _send(self, worker: int, command: str, data: Any) -> None:
        self._remotes[worker].send((command, data))
        self._unanswered[worker] += 1

    def _receive(self, worker: int) -> Any:
        """The worker's answer to the last command sent to it. Answers to earlier ones are dropped: they are
        left in the pipe when a Ctrl-C cut a step short in this process, and train-ppo's checkpoint then asks
        the workers for their reset counts."""
        while True:
            try:
                status, value = self._remotes[worker].recv()
            except EOFError:
                raise RuntimeError(f"vector env worker {worker + 1} (shard {worker + 1}) died "
                                   f"(exit code {self._processes[worker].exitcode})") from None
            self._unanswered[worker] -= 1
            if self._unanswered[worker] == 0:
                break
        if status == "error":
            raise RuntimeError(f"vector env worker {worker + 1} (shard {worker + 1}) failed:\n{value}")
        return value

    def _everywhere(self, command: str, remote_data: Sequence[Any], local: Callable[[], Any]) -> list[Any]:
        """Send each worker its command, run the local shard's meanwhile, then collect: one result per shard."""
        for worker, data in enumerate(remote_data):
            self._send(worker, command, data)
        first = local()
        return [first] + [self._receive(k) for k in range(len(self._remotes))]

    def _shard_slices(self) -> list[slice]:
        return [slice(int(a), int(b)) for a, b in zip(self._starts, self._starts[1:])]

    def _by_shard(self, indices) -> list[list[int]]:
        """The env indices in `indices` as each shard's own indices."""
        per_shard: list[list[int]] = [[] for _ in range(self.shards)]
        for i in self._get_indices(indices):
            shard = int(np.searchsorted(self._starts, i, side="right")) - 1
            per_shard[shard].append(int(i - self._starts[shard]))
        return per_shard

    # -- VecEnv ---------------------------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        seeds = [self._seeds[s] for s in self._shard_slices()]

        def local():
            self._local._seeds = seeds[0]
            return self._local.reset()

        observations = self._everywhere("reset", seeds[1:], local)
        self._reset_seeds()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.concatenate(observations)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs, -1)

    def step_wait(self):
        actions = [self._actions[s] for s in self._shard_slices()]

        def local():
            self._local.step_async(actions[0])
            return self._local.step_wait()

        results = self._everywhere("step", actions[1:], local)
        observations, rewards, dones, infos = zip(*results)
        return (np.concatenate(observations), np.concatenate(rewards), np.concatenate(dones),
                [info for shard in infos for info in shard])

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        per_shard = self._by_shard(indices)
        values = self._everywhere("get_attr", [(attr_name, i) for i in per_shard[1:]],
                                  lambda: self._local.get_attr(attr_name, per_shard[0]))
        return [value for shard in values for value in shard]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        per_shard = self._by_shard(indices)
        self._everywhere("set_attr", [(attr_name, value, i) for i in per_shard[1:]],
                         lambda: self._local.set_attr(attr_name, value, per_shard[0]))

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        per_shard = self._by_shard(indices)
        values = self._everywhere(
            "env_method", [(method_name, method_args, method_kwargs, i) for i in per_shard[1:]],
            lambda: self._local.env_method(method_name, *method_args, indices=per_shard[0], **method_kwargs))
        return [value for shard in values for value in shard]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return self._local.get_images()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._everywhere("close", [None] * len(self._remotes), self._local.close)
        finally:
            self._terminate()

    def _terminate(self) -> None:
        for remote in self._remotes:  # a worker still waiting for a command then ends (EOFError)
            remote.close()
        for process in self._processes:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
                process.join()
