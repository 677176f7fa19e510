"""The API's boundaries: wrong types, out-of-range numbers and awkward inputs get an error that
names the function, the argument or the file and what is wrong, never numpy's or Python's own."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import decpomdp as dp
from decpomdp import cli

REPO = Path(__file__).resolve().parent.parent


def run(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


# -- types and ranges of the computing functions -----------------------------------------------------
@pytest.mark.parametrize("call,error,message", [
    (lambda m: dp.solve("dectiger", nodes=2), TypeError,
     "solve: model must be a DecPOMDP, got str 'dectiger' (dp.models.get('dectiger') gives the model it names)"),
    (lambda m: dp.evaluate(m, None), TypeError, "evaluate: policy must be a JointPolicy"),
    (lambda m: dp.simulate(m, "policy.json"), TypeError, "simulate: policy must be a JointPolicy"),
    (lambda m: dp.e_step(m, None), TypeError, "e_step: policy must be a JointPolicy"),
    (lambda m: dp.plan("dectiger", None), TypeError, "plan: model must be a DecPOMDP"),
    (lambda m: dp.random_policy(m, 2.5), dp.PolicyError, "nodes must be an integer >= 1 (or one per agent), got 2.5"),
    (lambda m: dp.random_policy(m, -1), dp.PolicyError, "nodes must be an integer >= 1 (or one per agent), got -1"),
    (lambda m: dp.random_policy(m, 0), dp.PolicyError, "nodes must be an integer >= 1 (or one per agent), got 0"),
    (lambda m: dp.random_policy(m, [2, True]), dp.PolicyError, "got True"),
    (lambda m: dp.random_policy(m, 2, seed=-1), ValueError,
     "seed must be None, an integer >= 0, a SeedSequence or a numpy Generator, got -1"),
    (lambda m: dp.simulate(m, dp.random_policy(m, 1, seed=0), 10, seed=-1), dp.EvaluationError,
     "seed must be None, an integer >= 0"),
    (lambda m: dp.solve(m, seed=-1), dp.SettingsError, "seed must be >= 0, got -1"),
])
def test_wrong_arguments_are_named(call, error, message):
    with pytest.raises(error) as info:
        call(dp.models.dectiger())
    assert message in str(info.value)


# -- factors -----------------------------------------------------------------------------------------
def test_factor_tables_and_operations_are_checked():
    with pytest.raises(dp.files.ResourceError, match=r"a table of shape \(2, 2, .*\) would need about 8 TiB"):
        dp.Factor(np.broadcast_to(1.0, (2,) * 40), [f"x{i}" for i in range(40)])
    with pytest.raises(dp.FactorError, match=r"index names must be strings, got 0 \(int\)"):
        dp.Factor([1.0, 2.0], [0])
    with pytest.raises(dp.FactorError, match="table holds a number too large for a float"):
        dp.Factor([10**400], ["s"])
    f = dp.Factor([[0.9, 0.1], [0.2, 0.8]], ["s", "s'"], children=["s'"])
    with pytest.raises(dp.FactorError, match="value 0.5 of 's' is not an integer"):
        f.restrict({"s": 0.5})
    assert f.restrict({"s": np.int64(1)}).data.tolist() == [0.2, 0.8]
    with pytest.raises(dp.FactorError, match=r"summing out \['s'\] overflows"):
        dp.Factor([1e308, 1e308], ["s"]).marginalize(["s"])
    with pytest.raises(dp.FactorError, match="the product of U\\(s\\), U\\(t\\) overflows"):
        dp.Factor([1e308], ["s"]).product(dp.Factor([1e308], ["t"]))
    many = [dp.Factor([1.0, 1.0], [f"v{i}"]) for i in range(40)]
    with pytest.raises(dp.files.ResourceError, match=r"the product of .* \(over 40 indices: 2 x 2 .*\) would need"):
        many[0].product(*many[1:])


# -- messages about inputs ------------------------------------------------------------------------------
def test_a_number_too_long_for_python_names_the_policy_file(tmp_path, capsys):
    path = tmp_path / "policy.json"
    path.write_text('{"format": "decpomdp-fsc/1", "agents": [{"nu": [1' + "0" * 5000 + ']}]}')
    code, out, err = run(capsys, "evaluate", "dectiger", path)
    assert code == 2
    assert f"{path}: not a policy file: a number of more than {sys.get_int_max_str_digits()} digits" in err
    assert "set_int_max_str_digits" not in err


def test_awkward_model_specs_are_named(tmp_path, capsys):
    loop = tmp_path / "loop.dpomdp"
    loop.symlink_to(loop)
    dangling = tmp_path / "gone.dpomdp"
    dangling.symlink_to(tmp_path / "nowhere.dpomdp")
    cases = [(loop, f"{loop}: a symbolic link that loops"),
             (dangling, f"{dangling}: a symbolic link to {tmp_path / 'nowhere.dpomdp'}, which does not exist"),
             ("", "an empty model spec: give a built-in name (decpomdp info --list) or a model file"),
             (tmp_path, f"{tmp_path}: is a directory, not a model file")]
    for spec, message in cases:
        with pytest.raises(dp.ModelError) as info:
            dp.models.get(spec)
        assert message in str(info.value)
    code, out, err = run(capsys, "info", loop)
    assert code == 2 and "a symbolic link that loops" in err


def test_a_model_file_with_old_mac_line_ends_reads_as_the_same_model(tmp_path):
    path = tmp_path / "tiger.dpomdp"
    dp.save(dp.models.dectiger(), path)
    cr = tmp_path / "cr.dpomdp"
    cr.write_bytes(path.read_bytes().replace(b"\n", b"\r"))
    assert dp.load(cr).digest() == dp.load(path).digest()


def test_evaluate_takes_the_policy_files_discount_where_the_models_is_one(tmp_path, capsys):
    model = tmp_path / "box.dpomdp"
    dp.save(dp.models.dectiger().with_discount(1.0), model)
    policy = tmp_path / "policy.json"
    m = dp.models.dectiger()
    pol = dp.random_policy(m, 2, seed=0)
    pol.save(policy, discount=0.9)
    code, out, err = run(capsys, "evaluate", model, policy)
    assert code == 0, err
    assert float(out) == pytest.approx(dp.evaluate(m, pol), abs=1e-9)
    assert f"note: evaluating with the discount 0.9 that {policy} records (the model's is 1" in err
    code, out, err = run(capsys, "simulate", model, policy, "--episodes", "50")
    assert code == 0 and "simulating with the discount 0.9" in err


# -- Ctrl-C while the package is still being imported --------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.005, 0.05, 0.15])
def test_ctrl_c_during_the_imports_ends_quietly(delay):
    """The console script's code (``from decpomdp_launch import main; sys.exit(main())``), stopped
    by a SIGINT the process sends itself after ``delay`` seconds of its own CPU time from just
    before ``main``: while the package imports (numpy's extension modules among them, where the
    interrupt may surface as an ImportError), or later.  CPU time, not wall time, so that a loaded machine cannot move the interrupt ahead
    of ``main`` (before it, Python's own traceback is all there can be)."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    script = ("import os, signal, sys\nfrom decpomdp_launch import main\n"
              "signal.signal(signal.SIGVTALRM, lambda *a: os.kill(os.getpid(), signal.SIGINT))\n"
              f"signal.setitimer(signal.ITIMER_VIRTUAL, {delay!r})\n"
              "sys.exit(main())")
    done = subprocess.run([sys.executable, "-c", script, "info", "dectiger"], capture_output=True, text=True,
                          env=env, timeout=60)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode in (0, 130), (done.returncode, done.stderr)  # finished already, or stopped quietly
    if done.returncode == 130:
        assert done.stderr.strip().endswith("interrupted") and len(done.stderr.strip().splitlines()) == 1, done.stderr


@pytest.mark.slow
def test_ctrl_c_where_python_cannot_raise_it_during_the_imports_still_ends_quietly():
    """A Ctrl-C whose KeyboardInterrupt is raised where Python can only report it as unraisable
    (importlib's module-lock callbacks; here an object's ``__del__`` while ``decpomdp.cli`` is being
    found): no "Exception ignored" traceback, and the command still stops with 130."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    script = ("import os, signal, sys\nfrom decpomdp_launch import main\n"
              "class Bomb:\n"
              "    def __del__(self):\n"
              "        os.kill(os.getpid(), signal.SIGINT)\n"
              "class Finder:\n"
              "    def find_spec(self, name, path=None, target=None):\n"
              "        if name == 'decpomdp.cli':\n"
              "            Bomb()\n"
              "sys.meta_path.insert(0, Finder())\n"
              "sys.exit(main())")
    done = subprocess.run([sys.executable, "-c", script, "info", "dectiger"], capture_output=True, text=True,
                          env=env, timeout=60)
    assert (done.returncode, done.stdout, done.stderr) == (130, "", "decpomdp: interrupted\n")


# -- picture sizes (found by the command-line fuzz) ---------------------------------------------------
@pytest.mark.parametrize("options,message", [
    (["--dpi", "0"], "picture resolution (dpi) must be an integer >= 20, got 0"),
    (["--dpi", "1"], "picture resolution (dpi) must be an integer >= 20, got 1"),
    (["--width", "0"], "picture width must be an integer >= 1 pixels, got 0"),
    (["--width", "1000000", "--height", "1000000"], "a picture of 1000000 x 1000000 pixels would need about"),
])
def test_picture_sizes_are_checked_before_the_work(tmp_path, capsys, options, message):
    result = tmp_path / "r.json"
    m = dp.models.dectiger()
    dp.solver.write_result(result, dp.solve(m, nodes=1, restarts=1, max_iter=2), m, "dectiger")
    for argv in (["plot", result, "-o", tmp_path / "fig.png"], ["draw", "dectiger", "-o", tmp_path / "dbn.png"]):
        # draw takes a size where both sides are given
        extra = options + (["--height", "5"] if argv[0] == "draw" and "--height" not in options
                           and "--width" in options else [])
        code, out, err = run(capsys, *argv, *extra)
        assert code == 2 and message in err and "Traceback" not in err, (argv, err)
    assert not (tmp_path / "fig.png").exists() and not (tmp_path / "dbn.png").exists()
