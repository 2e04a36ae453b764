"""Build hook: the data files the package reads at run time go into its wheel and its sdist.

The pre-trained CS weights have one copy in the repository, ``client-sdk/data/`` (the Rust brain
embeds the same file), outside this project's directory. ``build_py`` copies them into the
package as ``swarmstep/data/``; ``sdist`` puts them at that place in the archive, so that a
wheel built from the sdist (where ``../data`` is gone) finds them there. Everything else is in
pyproject.toml.
"""

from __future__ import annotations

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

HERE = Path(__file__).resolve().parent
#: (file in the repository, relative to this directory; where it goes in the package).
DATA = [("../data/pretrained_weights.json", "swarmstep/data/pretrained_weights.json")]


def source_of(repo: str, packaged: str) -> Path:
    """The file in the checkout, else (building from an sdist) the sdist's copy."""
    for candidate in (HERE / repo, HERE / packaged):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"{repo}: a data file of the package is missing (neither {packaged})")


class BuildPy(build_py):
    """Copies :data:`DATA` into the build tree beside the modules."""

    def run(self) -> None:
        super().run()
        for repo, packaged in DATA:
            target = Path(self.build_lib) / packaged
            self.mkpath(str(target.parent))
            self.copy_file(str(source_of(repo, packaged)), str(target))

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        outputs: list[str] = super().get_outputs(include_bytecode)
        return outputs + [str(Path(self.build_lib) / packaged) for _, packaged in DATA]


class Sdist(sdist):
    """Puts :data:`DATA` into the archive at their place in the package."""

    def make_release_tree(self, base_dir: str, files: list[str]) -> None:
        super().make_release_tree(base_dir, files)
        for repo, packaged in DATA:
            target = Path(base_dir) / packaged
            self.mkpath(str(target.parent))
            self.copy_file(str(source_of(repo, packaged)), str(target))


setup(cmdclass={"build_py": BuildPy, "sdist": Sdist})
