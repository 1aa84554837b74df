"""Install-time check run by `make`: Mitsuba's fast CPU variant needs LLVM.

`llvm_ad_rgb` needs a recent libLLVM at run time (15 loads but crashes in its first kernel); Debian ships it as `libllvm19`.
We install it with apt only when the variant cannot load, and never fail the
install over it: the renderer falls back to `scalar_rgb` with a warning.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys



def llvm_variant_loads() -> bool:
    """True when llvm_ad_rgb compiles and runs a kernel (loading alone is not enough:
    libLLVM 15 loads, then aborts on the first kernel with 'Cannot select: fminimum')."""
    from render.mitsuba_renderer import probe_variant

    ok, why = probe_variant("llvm_ad_rgb")
    if not ok:
        print(f"mitsuba: llvm_ad_rgb probe failed: {why}")
    return ok


def main() -> int:
    if llvm_variant_loads():
        print("mitsuba: llvm_ad_rgb variant loads")
        return 0
    apt = shutil.which("apt-get")
    if apt and os.geteuid() == 0:
        print("mitsuba: llvm_ad_rgb cannot load; installing Debian's libllvm19 ...")
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        subprocess.run([apt, "update", "-qq"], env=env, check=False)
        subprocess.run([apt, "install", "-y", "-qq", "libllvm19"], env=env, check=False)
    if llvm_variant_loads():
        print("mitsuba: llvm_ad_rgb variant loads")
    else:
        print("WARNING: mitsuba llvm_ad_rgb unavailable; rendering falls back to the slow scalar_rgb variant",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
