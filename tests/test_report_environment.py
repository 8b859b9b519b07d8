"""A report names the versions and CPU its runs recorded, not the renderer's: a report re-rendered on another machine,
or after an upgrade, says both when they differ (harness.report.header.environment_lines)."""
from harness import provenance, report
from harness.report import header

HERE = {k: v for k, v in provenance.versions().items() if v != "not installed"}
CPU = provenance.cpu_model()
INFO = {"device": "cpu", "jobs": 2}


def _environment_lines(metas, info, concurrency):
    return header.environment_lines(metas, header.gather(info), concurrency)


def _meta(cpu: str = CPU, **versions) -> dict:
    return {"machine": {"host_cpu": cpu, "cores": 2}, "versions": {**HERE, **versions}}


def test_runs_from_this_machine_read_as_one_line_each():
    lines = _environment_lines([_meta(), _meta()], INFO, None)
    assert lines == [f"- versions: {', '.join(f'{k} {v}' for k, v in HERE.items())}",
                     f"- machine: {CPU}, {provenance.machine('cpu')['cores']} cores; device `cpu`, 2 parallel trials, 1 torch thread each"]
    assert _environment_lines([], INFO, None) == lines  # nothing recorded (Table 1 of old, tests): the renderer's, as before


def test_runs_from_another_machine_and_version_say_so_and_name_the_renderer():
    metas = [_meta("Other CPU", mujoco="0.0.1"), _meta("Other CPU", mujoco="0.0.1"), _meta()]
    versions, machine, rendered = _environment_lines(metas, INFO, "one profile at a time")
    assert versions.startswith("- versions of the runs (as they recorded them): python ")
    assert f"mujoco 0.0.1 (2 runs) or {HERE['mujoco']} (1 run)" in versions
    assert machine == f"- machine of the runs: Other CPU (2 runs) or {CPU} (1 run); device `cpu`, one profile at a time, 1 torch thread each"
    assert rendered == f"- this report was rendered with mujoco {HERE['mujoco']}, on {CPU} ({provenance.machine('cpu')['cores']} cores)"
    block = report.provenance_block("t", "smoke", None, INFO, metas=metas, concurrency="one profile at a time")
    assert machine in block and rendered in block and "\n- machine: " not in block


def test_a_cpu_alone_that_differs_is_named():
    versions, machine, rendered = _environment_lines([_meta("Other CPU")], INFO, None)
    assert versions == f"- versions of the runs (as they recorded them): {', '.join(f'{k} {v}' for k, v in HERE.items())}"
    assert machine.startswith("- machine of the runs: Other CPU; ")
    assert rendered.startswith("- this report was rendered with the same versions, on ")
