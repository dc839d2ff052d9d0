"""run.json's `machine` block: what decides a run's float numbers, recorded, compared and reported."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from tiny import tiny_profile
from rlhab.jobs import run_train
from rlhab.report.select import MACHINES_NOTE, machines_note
from rlhab.runs.machine import cpu_model, describe_signature, machine_info, resumed_machines, run_signatures

INTEL = {"cpu": "Intel(R) Xeon(R) Platinum 8488C", "arch": "x86_64", "torch": "2.13.0+cpu", "numpy": "2.4.6", "blas": "mkl, AVX512",
         "threads": 1, "env": {}}  # fmt: skip
AMD = {**INTEL, "cpu": "AMD EPYC 9R14"}


def test_the_cpu_model_is_read_from_cpuinfo(tmp_path):
    x86 = tmp_path / "x86"
    x86.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD   EPYC 9R14 96-Core Processor\nflags\t: fpu\n")
    assert cpu_model.__wrapped__(x86) == "AMD EPYC 9R14 96-Core Processor"
    arm = tmp_path / "arm"
    arm.write_text("processor\t: 0\nBogoMIPS\t: 243.75\nCPU implementer\t: 0x41\nCPU architecture: 8\nCPU part\t: 0xd40\n")
    assert cpu_model.__wrapped__(arm) == "implementer 0x41 part 0xd40"


def test_the_block_names_cpu_versions_blas_and_threads_where_torch_is_loaded():
    import torch

    block = machine_info()
    assert block["cpu"] == cpu_model() and block["numpy"] and block["torch"] == torch.__version__
    assert block["threads"] == torch.get_num_threads() and block["blas"].endswith(torch.backends.cpu.get_cpu_capability())


def test_signatures_compare_what_changes_the_numbers_and_ignore_the_rest():
    assert run_signatures({"machine": INTEL}) == run_signatures({"machine": {**INTEL, "env": {"OMP_NUM_THREADS": "1"}}})
    assert run_signatures({"machine": INTEL}) != run_signatures({"machine": {**INTEL, "threads": 2}})
    assert run_signatures({}) == []  # written before run.json recorded its machine
    assert len(run_signatures({"machine": AMD, "earlier_machines": [INTEL]})) == 2
    assert describe_signature(run_signatures({"machine": INTEL})[0]) == "Intel(R) Xeon(R) Platinum 8488C, torch 2.13.0+cpu, mkl, AVX512, 1 thread"
    # a resume lists each other machine once, and not the one it runs on now
    assert resumed_machines({"machine": INTEL}, INTEL) == []
    assert resumed_machines({"machine": INTEL}, AMD) == [INTEL]
    assert resumed_machines({"machine": AMD, "earlier_machines": [INTEL]}, AMD) == [INTEL]
    assert resumed_machines({"machine": INTEL, "earlier_machines": [AMD, INTEL]}, AMD) == [INTEL]


@dataclass
class _Run:
    kind: str
    meta: dict


def test_the_report_says_in_one_line_when_learned_runs_come_from_different_machines():
    same = [_Run("baseline", {"machine": INTEL}), _Run("evaluate", {"machine": INTEL}), _Run("train", {"machine": INTEL})]
    assert machines_note(same) is None
    assert machines_note([_Run("baseline", {"machine": AMD}), *same]) is None  # a baseline uses no torch kernels
    note = machines_note([*same, _Run("train", {"machine": AMD})])
    assert note.startswith(MACHINES_NOTE) and "\n" not in note
    assert "Intel(R) Xeon(R) Platinum 8488C" in note and "AMD EPYC 9R14" in note
    assert machines_note([_Run("evaluate", {}), _Run("train", {"machine": AMD})]) is None  # unknown is not a difference


def test_a_training_resumed_on_another_machine_keeps_the_earlier_one(tmp_path, winds6):
    out = tmp_path / "r"
    run_train(profile=tiny_profile(), out_dir=out, winds=winds6)
    meta = json.loads((out / "run.json").read_text())
    assert meta["machine"]["cpu"] == cpu_model() and "earlier_machines" not in meta
    meta["machine"] = INTEL if cpu_model() != INTEL["cpu"] else AMD  # as if the first session ran elsewhere
    Path(out / "run.json").write_text(json.dumps(meta))
    run_train(resume=out, steps=280, winds=winds6)
    again = json.loads((out / "run.json").read_text())
    assert again["machine"]["cpu"] == cpu_model() and again["earlier_machines"] == [meta["machine"]]
