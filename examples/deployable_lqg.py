"""Make a deployable LQG: loop transfer recovery to a disk margin of 0.5, then export it as C99 and (with a C
compiler) build it and run one second of the paper road's sensor samples through it.

Run: python examples/deployable_lqg.py [OUT_DIR]
"""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ridelab.config import builtin
from ridelab.design import design
from ridelab.export import controller_export, write_export

d = design(builtin())  # its lqg_robust: ltr = "auto", disk_margin = 0.5
ctrl = d.controllers["lqg_robust"]
print(f"lqg_robust: disk margin {ctrl.facts['ltr']['disk_margin']:.3f} at recovery level {ctrl.facts['ltr']['level']:.0f}")
out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="ridelab-export-"))
out.mkdir(parents=True, exist_ok=True)
e = controller_export(d, "lqg_robust")
files = write_export(e, "c", out) + write_export(e, "json", out)
print("wrote", ", ".join(str(f) for f in files))
cc = shutil.which("cc")
if cc is None:
    print("no C compiler here: compile ridelab_lqg_robust.c on the target (C99, libm only)")
else:
    main = out / "main.c"
    main.write_text(
        '#include <stdio.h>\n#include "ridelab_lqg_robust.h"\nint main(void) {\n'
        f"    double y[{len(e.sensors)}] = {{0}}, u[{len(e.forces)}];\n    lqg_robust_init();\n"
        "    for (int k = 0; k < 1000; ++k) lqg_robust_step(y, u);\n"
        '    printf("u = %g %g N after 1 s of zero sensor samples\\n", u[0], u[1]);\n    return 0;\n}\n',
        encoding="utf-8",
    )
    exe = out / "controller"
    subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-O2", "-o", str(exe), str(main), str(out / "ridelab_lqg_robust.c"),
                    "-lm"], check=True)  # fmt: skip
    print(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.strip())
