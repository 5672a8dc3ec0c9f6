"""`maryland_mj.bench.provenance`: the fingerprint a stored case is kept under follows the
code that computed it, a user's controller file included (a resume never reuses numbers
of other code).
"""

from maryland_mj.bench import provenance


def test_fingerprint_follows_the_user_controller_file(user_controllers, user_controllers_source):
    before = provenance.case_fingerprint(f"{user_controllers}:Fine")
    assert before == provenance.case_fingerprint(f"{user_controllers}:Fine(kp=1)")
    user_controllers.write_text(user_controllers_source + "\n# edited\n")
    assert provenance.case_fingerprint(f"{user_controllers}:Fine") != before
    assert provenance.case_fingerprint("pid") == provenance.case_fingerprint("fopid")


def test_the_fingerprint_follows_the_design_libraries(monkeypatch):
    """P7: SciPy, python-control and numba, which the designs and the motor use, were
    not in the fingerprint: a resumed sweep reused cases another release would change."""
    from maryland_mj.bench import provenance

    fingerprint = provenance.code_fingerprint.__wrapped__  # not the process's cached one
    before = fingerprint()
    monkeypatch.setattr(provenance, "_library_versions", lambda: [("scipy", "0.0")])
    assert fingerprint() != before


def test_the_fingerprint_follows_the_data_files_a_controller_names(tmp_path):
    """P7: a controller's data files (a policy's weights) were not in the fingerprint: a
    resumed sweep kept the cases of the old weights. `Controller.data_files` names them."""
    (tmp_path / "weights.txt").write_text("1.0")
    source = (
        "from maryland_mj.controllers import JointController\n"
        "class Reads(JointController):\n"
        "    data_files = ('weights.txt',)\n"
        "    def update(self, obs):\n"
        "        return 0.0 * obs.theta\n"
        "class Missing(Reads):\n"
        "    data_files = ('absent.npz',)\n"
    )
    (tmp_path / "reads.py").write_text(source)
    spec = f"{tmp_path / 'reads.py'}:Reads"
    before = provenance.case_fingerprint(spec)
    (tmp_path / "weights.txt").write_text("2.0")
    assert provenance.case_fingerprint(spec) != before
    import pytest

    with pytest.raises(ValueError, match=r"Missing.data_files names .*absent.npz, which is not"):
        provenance.case_fingerprint(f"{tmp_path / 'reads.py'}:Missing")
