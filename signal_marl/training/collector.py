"""The collector: the training environments run in processes of their own (``collector_workers``),
concurrently with learning, or in this process in turn with it (``collector_workers=0``)."""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator

from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.weight_update import SharedMemWeightSyncScheme

import signal_marl
from signal_marl.pool import ctrl_c_held
from signal_marl.training.config import DQNConfig
from signal_marl.training.environment import env_factory


@contextlib.contextmanager
def make_collector(
    config: DQNConfig, policy: TensorDictSequential, first_episode: int = 0
) -> Iterator[Collector]:
    """An endless collector of ``config.frames_per_batch`` frames a batch under ``policy``, from
    training episode ``first_episode`` on; its workers are shut down and their temporary files
    removed when the block ends, however it ends.

    The workers' temporary files (each episode's routes, SUMO's log) go in a folder of this process,
    removed after them: a killed worker leaves nothing behind. Each worker keeps a private copy of
    the policy, replaced between two of its steps after each batch (TorchRL 0.16's default, opted
    into): a worker that does not take an update within TorchRL's timeout (60 s) no longer holds the
    learner for good, as with 0.15's default. The workers never see a Ctrl-C (the learner stops them);
    an error in the block, when a worker has died, is the worker's death (`check_collector_workers`)."""
    count = config.collector_workers
    with contextlib.ExitStack() as cleanup:
        folder = cleanup.enter_context(
            tempfile.TemporaryDirectory(prefix="signal_marl-collector-", ignore_cleanup_errors=True)
        )
        env_fns = [env_factory(config, first_episode, worker, count, folder) for worker in range(count)]
        weight_sync = SharedMemWeightSyncScheme(atomic=True)
        cleanup.callback(weight_sync.shutdown)  # now: left to the interpreter's exit, it can hang there
        with ctrl_c_held():  # the workers start with Ctrl-C held: the learner alone takes it
            collector = Collector(
                create_env_fn=env_fns or env_factory(config, first_episode)(), policy=policy,
                frames_per_batch=config.frames_per_batch, total_frames=-1,
                auto_register_policy_transforms=False,
                **({"num_collectors": count, "sync": False, "weight_sync_schemes": {"policy": weight_sync}}
                   if env_fns else {}),
            )  # fmt: skip
        cleanup.callback(collector.shutdown)
        try:
            yield collector
        except Exception as error:  # a broken pipe or the like, when a worker died: its death is the error
            if not isinstance(error, signal_marl.SimulationError):  # (not the check's own already)
                check_collector_workers(collector)
            raise


def check_collector_workers(collector: Collector) -> None:
    """Refuse to go on once a collector worker has died (an error in its environment, a killed
    process): the weight sync that follows each batch waits for every worker's acknowledgement, a
    dead one's for TorchRL's timeout (60 s; for good with TorchRL 0.15's default scheme)."""
    ended = [(i, p.exitcode) for i, p in enumerate(getattr(collector, "procs", ())) if not p.is_alive()]
    failed = [(i, code) for i, code in ended if code != 0] or ended  # not one that then ended cleanly
    if failed:
        named = ", ".join(f"worker {i} (exit code {code})" for i, code in failed)
        raise signal_marl.SimulationError(
            f"the collector's {named} died, its error (if it raised one) printed above; "
            "--resume continues the run from its last checkpoint, if it has one"
        )
