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
