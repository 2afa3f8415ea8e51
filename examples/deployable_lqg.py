"""Make a deployable LQG: loop transfer recovery to a disk margin of 0.5, then export it as C99 and (with a C
compiler) build it and run one second of the paper road's sensor samples through it.

Run: python examples/deployable_lqg.py [OUT_DIR]
"""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ridelab.control.scenario import design
from ridelab.outputs.export import controller_export, recorded_run, write_export
from ridelab.scenario.files import builtin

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
    # one second of the paper road's sensor samples, from a recorded run of ridelab's compiled loop, and the forces
    # the controller gave there: the C program must give the same
    rec = recorded_run(d, "lqg_robust", 1000, seed=1)
    rows = ",\n".join("    {" + ", ".join(repr(float(v)) for v in row) + "}" for row in rec.y)
    ref = ",\n".join("    {" + ", ".join(repr(float(v)) for v in row) + "}" for row in rec.u)
    (out / "samples.h").write_text(
        f"static const double Y[{rec.y.shape[0]}][{rec.y.shape[1]}] = {{\n{rows}\n}};\n"
        f"static const double U_REF[{rec.u.shape[0]}][{rec.u.shape[1]}] = {{\n{ref}\n}};\n",
        encoding="utf-8",
    )
    main = out / "main.c"
    main.write_text(
        '#include <math.h>\n#include <stdio.h>\n#include "ridelab_lqg_robust.h"\n#include "samples.h"\n'
        "int main(void) {\n"
        f"    double u[{len(e.forces)}], worst = 0.0;\n    lqg_robust_init();\n"
        f"    for (int k = 0; k < {rec.y.shape[0]}; ++k) {{\n        lqg_robust_step(Y[k], u);\n"
        f"        for (int i = 0; i < {len(e.forces)}; ++i) worst = fmax(worst, fabs(u[i] - U_REF[k][i]));\n    }}\n"
        f'    printf("1 s of the paper road\'s sensor samples: last u = %g %g N; largest difference from ridelab\'s '
        f'forces %.3g N\\n", u[0], u[1], worst);\n    return 0;\n}}\n',
        encoding="utf-8",
    )
    exe = out / "controller"
    subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-O2", "-o", str(exe), str(main), str(out / "ridelab_lqg_robust.c"),
                    "-lm"], check=True)  # fmt: skip
    print(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.strip())
