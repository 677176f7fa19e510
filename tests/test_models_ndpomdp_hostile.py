"""Hostile and edited .ndpomdp files.

Edits of SDM'Studio's example4_3-1 file (FORMAT.md's worked example): a
network shorter than ``NumOfAgents`` says so instead of swallowing the next
header; conflicting duplicate lines are refused naming both lines; huge
sizes are refused before any table is allocated; warnings on the command
line are one plain line each.
"""

import warnings

import numpy as np
import pytest

from decpomdp.cli import main
from decpomdp.files import ResourceError
from decpomdp.models.flat import joint_tables
from decpomdp.models.formats import NdpomdpParseError, NdpomdpWarning, load_ndpomdp


def edited(problems, tmp_path, *replacements, name="edited.ndpomdp"):
    text = (problems / "ndpomdp" / "example4_3-1.ndpomdp").read_text()
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text)
    return path


def load_quiet(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NdpomdpWarning)
        return load_ndpomdp(path, **options)


def test_a_network_shorter_than_num_of_agents_is_refused_with_the_counts(problems, tmp_path):
    # NumOfAgents=5 (line 2), but the Network (line 8) has 4 rows: line 13 is the next header.
    path = edited(problems, tmp_path, ("NumOfAgents=4", "NumOfAgents=5"), ("NumOfActions=2:2:2:2", "NumOfActions=2:2:2:2:2"))
    with pytest.raises(NdpomdpParseError) as info:
        load_quiet(path)
    message = str(info.value)
    assert message.startswith(f"{path}, line 13: section Network (line 8) has 4 rows, but NumOfAgents=5 (line 2) "
                              "asks for 5: line 13 is the header StartingBelief")


def test_a_belief_shorter_than_num_of_states_is_refused_with_the_counts(problems, tmp_path):
    path = edited(problems, tmp_path, ("0.000000\n0.000000\n0.000000\n0.000000\n1.000000\n0.000000\n",
                                       "0.000000\n0.000000\n0.000000\n0.000000\n1.000000\n"))
    with pytest.raises(NdpomdpParseError, match=r"line 19: section StartingBelief \(line 13\) has 5 rows, but "
                                                r"NumOfStates=6 \(line 3\) asks for 6: line 19 is the header Reward"):
        load_quiet(path)


@pytest.mark.parametrize("old,new,message", [
    ("0 1 0.175000", "0 1 0.175000\n0 1 0.175",
     None),  # the same value twice: accepted
    ("0 1 0.175000", "0 1 0.175000\n0 1 0.275000",
     r"line 41: Transitions: s=0, s'=1 is given 0.275 here and 0.175 on line 40"),
    ("0 0 1 0 0.900000", "0 0 1 0 0.900000\n0 0 1 0 0.800000",
     r"line 78: Observations: agent 0, s'=0, a=1, o=0 is given 0.8 here and 0.9 on line 77"),
])
def test_conflicting_duplicate_lines_are_refused_with_both_line_numbers(problems, tmp_path, old, new, message):
    path = edited(problems, tmp_path, (old, new))
    if message is None:
        a = joint_tables(load_quiet(path))
        b = joint_tables(load_quiet(problems / "ndpomdp" / "example4_3-1.ndpomdp"))
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
        return
    with pytest.raises(NdpomdpParseError, match=message):
        load_quiet(path)


@pytest.mark.parametrize("old,new,line", [
    ("NumOfStates=6", "NumOfStates=99999999999", 3),
    ("NumOfObservations=2", "NumOfObservations=99999999999", 6),
    ("NumOfActions=2:2:2:2", "NumOfActions=2:2:99999999999:2", 4),
])
def test_huge_sizes_are_refused_before_allocating(problems, tmp_path, old, new, line):
    path = edited(problems, tmp_path, (old, new))
    with pytest.raises((ResourceError, NdpomdpParseError)) as info:
        load_quiet(path)
    message = str(info.value)
    assert message.startswith(f"{path}, line {line}: ") and "99999999999" in message


def test_moderate_sizes_are_checked_against_the_memory_limit(problems, tmp_path):
    path = edited(problems, tmp_path)
    assert load_quiet(path, memory_limit="100K").n_agents == 4
    # 200 states: the transition table and its copies, 8 x (4 x 200^2 + 4^2 + 3 x 200 x 4 + 200) bytes = 1.24 MiB
    path = edited(problems, tmp_path, ("NumOfStates=6", "NumOfStates=200"))
    with pytest.raises(ResourceError, match=r"line 3: the tables of 200 states, 4 agents, 1 observations and "
                                            r"NumOfActions=1 would need about 1.24 MiB, more than the memory limit "
                                            r"of 100 KiB"):
        load_quiet(path, memory_limit="100K")


def test_warnings_on_the_command_line_are_plain_lines(problems, capfd):
    assert main(["info", str(problems / "ndpomdp" / "example5P_3-1.ndpomdp")]) == 0
    err = capfd.readouterr().err
    lines = err.strip().splitlines()
    assert lines and all(line.startswith("decpomdp info: warning: example5P_3-1.ndpomdp: ") for line in lines)
    assert "warnings.warn" not in err and "NdpomdpWarning" not in err and ".py:" not in err
