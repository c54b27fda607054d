"""Build of flutterlab's optional compiled kernels (everything else is in pyproject.toml).

The extension is optional: when it cannot be built (no C compiler), the install goes on and the engine runs its
pure-Python path, which gives the same results to rounding (flutterlab.hbm.compiled says which one runs).
"""

from setuptools import Extension, setup

#: -O3; -fcx-fortran-rules: complex products and quotients inline (C99's Annex G NaN/inf recovery calls __muldc3 for
#: every product otherwise; the kernels treat any non-finite value as a numerical failure anyway); -fno-wrapv undoes
#: the -fwrapv of Python's own CFLAGS, which the kernels do not need (no integer in them may overflow) and which keeps
#: the compiler from simplifying their int loop indices (measured: the Hill tracker's p'/p on the rig, 88.3 -> 80.3 k
#: instructions an evaluation, the same bits)
COMPILE_ARGS = ["-O3", "-fcx-fortran-rules", "-fno-wrapv"]

try:
    from Cython.Build import cythonize
except ImportError:  # pragma: no cover - Cython is a build requirement (pyproject.toml)
    ext_modules = []
else:
    ext_modules = cythonize(
        [Extension("flutterlab.hbm._corrector", ["src/flutterlab/hbm/_corrector.pyx"],
                   extra_compile_args=COMPILE_ARGS, optional=True),
         Extension("flutterlab.stability._hill_track", ["src/flutterlab/stability/_hill_track.pyx"],
                   extra_compile_args=COMPILE_ARGS, optional=True),
         Extension("flutterlab.hbm._hessenberg", ["src/flutterlab/hbm/_hessenberg.pyx"],
                   extra_compile_args=COMPILE_ARGS, optional=True),
         Extension("flutterlab._scan", ["src/flutterlab/_scan.pyx"], extra_compile_args=COMPILE_ARGS, optional=True)],
        language_level=3,
    )

setup(ext_modules=ext_modules)
