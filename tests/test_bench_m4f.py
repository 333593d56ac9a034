"""The whole step's stack on the Cortex-M4F: csrc/bench/stack_tree.py (frames from GCC's
-fcallgraph-info=su .ci files, library code from the ELF's disassembly, summed along the call
graph) on hand-made inputs, and on the real build against the stack painted on the target
(csrc/bench/bench_m4f.c under qemu); bench/bench_cycle.py's targets and its message where the
cross tools are missing."""
from __future__ import annotations

import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "csrc" / "bench"))
sys.path.insert(0, str(ROOT / "bench"))

import stack_tree as st  # noqa: E402

# two units as GCC 12 writes them: a global (top) calling a static (file a's helper), a global of
# the other unit (mid) and a library function (sinf) only declared; mid calls memset
CI_A = r'''graph: { title: "src/a.c"
node: { title: "src/a.c:helper" label: "helper\nsrc/a.c:3:13\n40 bytes (static)" }
node: { title: "sinf" label: "sinf\n<built-in>" shape : ellipse }
edge: { sourcename: "src/a.c:helper" targetname: "sinf" label: "src/a.c:5:10" }
node: { title: "top" label: "top\nsrc/a.c:9:6\n100 bytes (static)" }
node: { title: "mid" label: "mid\ninclude/b.h:2:6" shape : ellipse }
edge: { sourcename: "top" targetname: "src/a.c:helper" label: "src/a.c:11:5" }
edge: { sourcename: "top" targetname: "mid" label: "src/a.c:12:5" }
}
'''
CI_B = r'''graph: { title: "src/b.c"
node: { title: "mid" label: "mid\nsrc/b.c:2:6\n16 bytes (static)" }
node: { title: "memset" label: "__builtin_memset\n<built-in>" shape : ellipse }
edge: { sourcename: "mid" targetname: "memset" }
}
'''
# the library code as arm-none-eabi-objdump -d prints it: sinf shrink-wraps its frame (push lr,
# sub sp #12 after an early return) and calls rem, which tail-branches (b.w) to kern; memset pushes
DUMP = '''
00007500 <sinf>:
    7500:\tee10 3a10 \tvmov\tr3, s0
    7504:\t4770      \tbx\tlr
    7506:\tb500      \tpush\t{lr}
    7508:\tb083      \tsub\tsp, #12
    750a:\tf000 f801 \tbl\t7600 <rem>
    750e:\td0f7      \tbeq.n\t7500 <sinf>
    7510:\te7f8      \tb.n\t7504 <sinf+0x4>

00007600 <rem>:
    7600:\te92d 4ff0 \tstmdb\tsp!, {r4, r5, r6, r7, r8, r9, sl, fp, lr}
    7604:\ted2d 8b04 \tvpush\t{d8-d9}
    7608:\tf5ad 7d00 \tsub.w\tsp, sp, #512\t@ 0x200
    760c:\tf000 b800 \tb.w\t7700 <kern>

00007700 <kern>:
    7700:\tf84d ed08 \tstr.w\tlr, [sp, #-8]!
    7704:\tbd00      \tpop\t{pc}

00009108 <memset>:
    9108:\tb530      \tpush\t{r4, r5, lr}
    910a:\tbd30      \tpop\t{r4, r5, pc}
'''


def test_objdump_frames_and_calls():
    frames, calls = st.parse_objdump(DUMP)
    assert frames == {"sinf": 4 + 12, "rem": 9 * 4 + 2 * 8 + 512, "kern": 8, "memset": 12}
    # branches inside a function (sinf+0x4) and to its own entry are not calls to others
    assert calls["rem"] == ["kern"] and "rem" in calls["sinf"]


def test_worst_path_across_units_and_library():
    frames, calls = st.merge([CI_A, CI_B], DUMP)
    b, path = st.worst("top", frames, calls)
    # top > helper > sinf > rem > kern beats top > mid > memset (100 + 28)
    assert b == 100 + 40 + 16 + 564 + 8
    assert path == ["top", "src/a.c:helper", "sinf", "rem", "kern"]
    assert st.worst("mid", frames, calls) == (28, ["mid", "memset"])


def test_unknown_recursive_dynamic_and_indirect_are_errors():
    frames, calls = st.merge([CI_A, CI_B])   # no ELF: sinf has no figure
    with pytest.raises(st.StackError, match="no stack figure for sinf"):
        st.worst("top", frames, calls)
    rec = CI_B.replace('targetname: "memset"', 'targetname: "mid"')
    with pytest.raises(st.StackError, match="recursion: mid > mid"):
        st.worst("mid", *st.merge([rec]))
    dyn = CI_B.replace("16 bytes (static)", "16 bytes (dynamic)")
    with pytest.raises(st.StackError, match="dynamic"):
        st.merge([dyn])
    bounded = CI_B.replace("16 bytes (static)", "24 bytes (dynamic,bounded)")
    assert st.worst("mid", *st.merge([bounded], DUMP))[0] == 24 + 12
    ind = DUMP.replace("b530      \tpush\t{r4, r5, lr}", "4798      \tblx\tr3")
    with pytest.raises(st.StackError, match="indirect"):
        st.worst("mid", *st.merge([CI_B], ind))
    movsp = DUMP.replace("bd30      \tpop\t{r4, r5, pc}", "46a5      \tmov\tsp, r4")
    with pytest.raises(st.StackError, match="no stack figure for memset"):
        st.worst("mid", *st.merge([CI_B], movsp))


def test_ctl_step_targets():
    import bench_cycle as bc
    rec = {m: {"instructions": 9000 * m // 3, "stack_bytes": 3600, "stack_bytes_painted": 3100}
           for m in (3, 9, 30)}
    t = bc.ctl_step_targets(rec)
    assert t["met"] == {"instructions_30": False, "growth_3_to_30": True, "stack": True,
                        "stack_bound_holds": True}
    rec[30]["instructions"] = 59_000
    rec[3]["instructions"] = 5_000
    rec[9]["stack_bytes_painted"] = 3700
    t = bc.ctl_step_targets(rec)
    assert t["met"] == {"instructions_30": True, "growth_3_to_30": False, "stack": True,
                        "stack_bound_holds": False}
    assert t["growth_3_to_30"] == pytest.approx(11.8)


def test_bench_cycle_without_cross_tools_says_so():
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_cycle.py")], capture_output=True,
                       text=True, env={**os.environ, "PATH": "/nonexistent"}, timeout=120)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "arm-none-eabi-gcc" in r.stderr and "qemu-system-arm" in r.stderr and "--no-m4f" in r.stderr


CROSS = all(shutil.which(t) for t in ("arm-none-eabi-gcc", "arm-none-eabi-objdump", "qemu-system-arm"))


@pytest.mark.skipif(not CROSS, reason="needs arm-none-eabi-gcc and qemu-system-arm (make tools)")
def test_target_stack_within_the_call_graph_bound():
    csrc = ROOT / "csrc"

    def make(target):
        return subprocess.run(["make", "-s", "--no-print-directory", "-C", str(csrc), target], check=True,
                              capture_output=True, text=True, timeout=600).stdout

    bound = int(re.search(r"^stack caic_ctl_step bytes=(\d+) path=caic_ctl_step>", make("m4f-stack"), re.M)[1])
    out = make("m4f-count")
    per = {}
    for what in ("ctl_step", "ctl_step_shipped", "ctl_step_shipped_ff"):   # the bench's and the rigs' configs
        painted = {int(m): int(n) for m, n in re.findall(rf"^m4f {what} m=(\d+) stack_bytes=(-?\d+)$", out, re.M)}
        ins = {int(m): int(n) for m, n in re.findall(rf"^m4f {what} m=(\d+) instructions_per_cycle=(\d+)$", out, re.M)}
        assert sorted(painted) == sorted(ins) == [3, 9, 30], what
        for m in painted:
            # the step writes its own frame at least (caic_ctl_step's .su figure) and never below the bound
            assert 536 <= painted[m] <= bound, (what, m, painted[m], bound)
            assert ins[m] > 0
        assert ins[3] < ins[9] < ins[30]
        per[what] = ins
    # the shipped configuration does more: the whole fit, a second pose's statics, the capstan band
    assert all(per["ctl_step"][m] < per["ctl_step_shipped"][m] < per["ctl_step_shipped_ff"][m] for m in (3, 9, 30))
    # the disassembly reading gives every core function the frame GCC's -fstack-usage gives it
    dump = subprocess.run(["arm-none-eabi-objdump", "-d", str(csrc / "build" / "arm" / "bench_m4f.elf")],
                          check=True, capture_output=True, text=True).stdout
    of, _ = st.parse_objdump(dump)
    n = 0
    for ci in (csrc / "build" / "arm").glob("*.ci"):
        frames, _ = st.parse_ci(ci.read_text())
        for title, b in frames.items():
            if b is not None:
                assert of[title.rsplit(":", 1)[-1]] == b, title
                n += 1
    assert n > 30
