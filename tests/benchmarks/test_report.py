"""benchmarks/report.py's reading of a compiled loop: its kernels by kind, by dependence and by source."""

import sys

sys.path.insert(0, "benchmarks")
import report  # noqa: E402

# A hand-made optimised HLO text in XLA's layout: the source tables, a loop body of five instructions
# that launch something (two of them in a chain of three after the parameter's unpacking), its entry.
HLO = """HloModule jit_online_chunk, is_scheduled=true

FileNames
1 "/site/mujoco/mjx/_src/forward.py"
2 "/repo/mjflock/env.py"
3 "/repo/training/core/learner.py"
4 "/repo/training/core/networks.py"

FunctionNames
1 "fwd_position"
2 "FlockEnv.step"
3 "Learner.online_chunk"
4 "Learner.update"
5 "Dense.__call__"

FileLocations
1 {file_name_id=1 function_name_id=1 line=10 end_line=10 column=1 end_column=9}
2 {file_name_id=2 function_name_id=2 line=20 end_line=20 column=1 end_column=9}
3 {file_name_id=3 function_name_id=3 line=30 end_line=30 column=1 end_column=9}
4 {file_name_id=3 function_name_id=4 line=40 end_line=40 column=1 end_column=9}
5 {file_name_id=4 function_name_id=5 line=50 end_line=50 column=1 end_column=9}

StackFrames
1 {file_location_id=3 parent_frame_id=1}
2 {file_location_id=2 parent_frame_id=1}
3 {file_location_id=1 parent_frame_id=2}
4 {file_location_id=4 parent_frame_id=1}
5 {file_location_id=5 parent_frame_id=4}

%body (p: (s32[], f32[7,3])) -> (s32[], f32[7,3]) {
  %p = (s32[], f32[7,3]) parameter(0)
  %i = s32[] get-tuple-element(%p), index=0
  %b = f32[7,3]{1,0} get-tuple-element(%p), index=1
  %physics = f32[7,3]{1,0} fusion(%b), kind=kLoop, calls=%f1, metadata={op_name="a" stack_frame_id=3}
  %reward = f32[7,3]{1,0} fusion(%physics), kind=kLoop, calls=%f2, metadata={op_name="b" stack_frame_id=2}
  %layer = f32[7,3]{1,0} fusion(%b), kind=kLoop, calls=%f3, metadata={op_name="c" stack_frame_id=5}
  %adam = f32[7,3]{1,0} fusion(%layer, %reward), kind=kLoop, calls=%f4, metadata={op_name="d" stack_frame_id=4}
  %next = s32[] add(%i, %i), metadata={op_name="e" stack_frame_id=1}
  %c = f32[7,3]{1,0} copy(%adam)
  ROOT %t = (s32[], f32[7,3]) tuple(%next, %c)
}

ENTRY %main (x: (s32[], f32[7,3])) -> (s32[], f32[7,3]) {
  %x = (s32[], f32[7,3]) parameter(0)
  ROOT %while.1 = (s32[], f32[7,3]{1,0}) while(%x), condition=%cond, body=%body
}
"""


def test_loop_body_parts_names_each_kernel_by_its_innermost_known_frame():
    parts = report.loop_body_parts(HLO, 7)
    # physics: MJX's frame under the env's; env: the env's own; update: networks.py under Learner.update, and
    # Learner.update alone; loop: the rest of learner.py; no source: the copy
    assert parts == {"physics (MJX)": 1, "env (mjflock)": 1, "update": 2, "loop": 1, "no source": 1}
    assert report.loop_body_parts(HLO, 5) == {}  # no loop carries a dimension of 5


def test_loop_body_ops_and_chain():
    assert report.loop_body_ops(HLO, 7) == {"fusion": 4, "add": 1, "copy": 1}
    assert report.loop_body_chain(HLO, 7) == 4  # physics, reward, adam, copy
