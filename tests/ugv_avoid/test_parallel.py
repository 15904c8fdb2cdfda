"""map_jobs on local workers: this process runs jobs beside the spawned ones, results come in input order, and a
job that raises stops the batch with its error, wherever it ran."""

import os

import pytest

from ugv_avoid.parallel import Backend, map_jobs, open_executor

JOB_MODULE = '''
import os
import time


def where(context, item):
    """(item, the pid that ran it); a slow first job, so that the others are shared out meanwhile."""
    if item == context.get("fail"):
        raise ValueError(f"job {item} failed in {os.getpid()}")
    time.sleep(context["first_s"] if item == 0 else 0.01)
    return item, os.getpid()


def record(context, item):
    """Leaves a file named after the item, then takes `sleep_s`; item `fail` raises at once."""
    if item == context["fail"]:
        raise ValueError(f"job {item} failed")
    open(os.path.join(context["folder"], str(item)), "w").close()
    time.sleep(context["sleep_s"])
'''


@pytest.fixture(scope="module")
def where(user_modules):
    (user_modules / "parallel_jobs.py").write_text(JOB_MODULE)
    import parallel_jobs

    return parallel_jobs.where


def test_this_process_and_the_workers_share_the_jobs_in_input_order(where):
    seen = []
    results = map_jobs(where, range(40), {"first_s": 2.0}, Backend("local", 2), on_result=lambda i, r: seen.append(i))
    assert [item for item, _ in results] == list(range(40)) and sorted(seen) == list(range(40))
    pids = {pid for _, pid in results}
    assert os.getpid() in pids and len(pids) == 2  # this process and one spawned worker


@pytest.mark.parametrize("fail", [0, 39])
def test_a_failing_job_raises_its_error(where, fail):
    with pytest.raises(ValueError, match=f"job {fail} failed"):
        map_jobs(where, range(40), {"first_s": 0.5, "fail": fail}, Backend("local", 2))


def test_a_batch_given_up_starts_no_more_of_its_jobs_in_the_workers(where, tmp_path):
    import time

    import parallel_jobs

    context = {"folder": str(tmp_path), "fail": 1, "sleep_s": 0.05}  # job 0 goes to the worker, 1 to this process
    with open_executor(Backend("local", 2), this_process_too=True) as executor:
        time.sleep(3.0)  # the worker is up, so it runs jobs while this process fails its first
        with pytest.raises(ValueError, match="job 1 failed"):
            executor.map(parallel_jobs.record, range(60), context)
        counts = []  # files left, every 0.5 s, until the count holds for 1 s (the worker's last job ended)
        while len(counts) < 3 or counts[-1] != counts[-3]:
            time.sleep(0.5)
            counts.append(len(list(tmp_path.iterdir())))
            assert len(counts) < 40, counts
        assert counts[-1] < 59, counts  # the worker did not go on through the rest of the batch


def test_next_job_keeps_to_the_last_key_while_one_is_left():
    from ugv_avoid.parallel import next_job

    assert next_job(["a", "b", "a"], "b") == 1
    assert next_job(["a", "b", "a"], "c") == 0  # none of its key left: the first
    assert next_job(["a", "b"], None) == 0  # no job taken yet


def test_with_an_affinity_each_process_keeps_to_the_key_it_started_on(where):
    """Two keys, alternating in the input: the worker and this process each take the first job of one key and
    then keep to it (only the last jobs may cross over, whichever side runs out first); the results are those
    of the input order, as without it."""
    with open_executor(Backend("local", 2), this_process_too=True) as executor:
        executor.map(where, [1], {"first_s": 0.0})  # the worker is up before the timed batch
        results = executor.map(where, range(1, 41), {"first_s": 0.0}, affinity=lambda item: item % 2)
    assert [item for item, _ in results] == list(range(1, 41))
    for key in (0, 1):
        pids = [pid for item, pid in results if item % 2 == key]
        assert max(pids.count(pid) for pid in set(pids)) >= 16, (key, pids)  # of 20
    assert len({pid for _, pid in results}) == 2
