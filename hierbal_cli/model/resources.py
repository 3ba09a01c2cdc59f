"""Where hierbal's models and their files live: the shipped TOMLs, the URDFs inside installed
wheels (``example-robot-data``), and the model TOML a name or path stands for."""

from __future__ import annotations

import importlib.metadata
import os
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from hierbal_cli.base.errors import BuildError
from hierbal_cli.base.paths import project_root

from ..arguments import path_like, shown
from ..errors import ConfigError, ModelError, UnknownModelError
from .spec import is_identifier


def models_dir() -> Path:
    """The shipped model TOMLs (``models/`` of the checkout or of the installed share folder)."""
    return project_root() / "models"


def known_models() -> list[str]:
    """Names of the model TOMLs shipped in ``models/``."""
    return sorted(p.stem for p in models_dir().glob("*.toml"))


def resolve_toml(name_or_path: str | Path) -> Path:
    """A model name (``talos``, a C identifier) or a TOML path → the TOML path; unknown names are
    refused."""
    name_or_path = path_like(name_or_path, "the model", ConfigError)
    p = Path(name_or_path)
    try:
        if p.suffix == ".toml":
            if not p.exists():
                raise ConfigError(
                    f"model TOML {shown(str(p))} does not exist: give an existing file or a model name"
                )
            if not p.is_file():
                raise ConfigError(
                    f"model TOML {shown(str(p))} is not a regular file: give a TOML file"
                )
            return p.resolve()
        name = str(name_or_path)
        candidate = models_dir() / f"{name}.toml"
        if (
            not is_identifier(name) or not candidate.is_file()
        ):  # a name never reaches outside models/
            raise UnknownModelError(name if len(name) <= 60 else name[:57] + "...", known_models())
        return candidate
    except OSError as exc:  # a name too long for the file system, a symlink loop, ...
        raise ConfigError(
            f"model {shown(str(name_or_path))} cannot be read ({exc.strerror}): give a model name "
            f"or the path of a model TOML"
        ) from None


# --------------------------------------------------------------------------- data classes


def locate_package_data(package: str, relpath: str) -> tuple[Path, Path]:
    """Find ``relpath`` in the share folder of an installed wheel (e.g. example-robot-data).

    Returns ``(file, share_dir)`` where ``share_dir`` is the folder that ``package://`` URIs of
    that wheel are relative to. Only the installed distribution's file list is used, and the path
    must be the file's whole path below ``share/<package>/``: a bare file name or the tail of a
    path would otherwise pick whichever of the wheel's files happens to end the same way (a
    wheel ships several URDFs of one robot, ``talos_reduced.urdf`` beside ``talos_full_v2.urdf``).
    """
    try:
        dist = importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        raise ModelError(f"package {package!r} is not installed: pip install {package}") from None
    rel = _package_relpath(package, relpath)
    marker = f"share/{package}/"
    wanted = marker + rel
    near: list[str] = []
    name = PurePosixPath(rel).name
    for f in dist.files or []:
        s = str(f).replace("\\", "/")
        if marker not in s:
            continue
        inside = s[s.index(marker) + len(marker) :]
        if inside == rel:
            path = Path(str(dist.locate_file(f))).resolve()
            if path.is_file():
                share = Path(str(path)[: str(path).rindex(f"/{package}/")])
                return path, share
        elif PurePosixPath(inside).name == name:
            near.append(inside)
    hint = (
        f"; files of that name there: {', '.join(sorted(near)[:4])}{' ...' if len(near) > 4 else ''}"
        if near
        else ""
    )
    raise ModelError(
        f"{rel!r} is not in the installed {package!r} wheel (looked for {wanted!r}{hint}): give "
        f"[urdf] path as the file's full path below share/{package}/, or reinstall {package}"
    )


def _package_relpath(package: str, relpath: str) -> str:
    """``relpath`` as a clean relative POSIX path (``./`` and doubled slashes dropped); an absolute
    path or one that climbs out with ``..`` is refused, since it could name a file outside the
    wheel."""
    pure = PurePosixPath(relpath.replace("\\", "/"))
    if pure.is_absolute() or ".." in pure.parts or not pure.parts or str(pure) == ".":
        raise ModelError(
            f"[urdf] path {relpath!r} must be a relative path inside the {package!r} wheel's "
            f"share folder (no leading /, no ..): fix [urdf] path"
        )
    return str(pure)


# --------------------------------------------------------------------------- workspaces

#: Environment variables: a build root for every model, and the per-user cache of the models
#: outside ``models/``.
BUILD_DIR_ENV = "HIERBAL_BUILD_DIR"
CACHE_ENV = "HIERBAL_CACHE"


@dataclass(frozen=True)
class Workspace:
    """Where the generated sources and the built library of one model live.

    ``generated``: the generated sources and ``manifest.json``; ``build``: the CMake build, the
    library ``libhierbal_<name>.so`` and its stamp; ``source_root``: hierbal's sources the
    library is built from (``csrc/``, ``CMakeLists.txt``); ``shipped``: the model is one of
    ``models/`` (its generated sources are part of hierbal).
    """

    name: str
    generated: Path
    build: Path
    source_root: Path
    shipped: bool

    @property
    def library(self) -> Path:
        return self.build / f"libhierbal_{self.name}.so"


#: Folders of the project no build or cache may go into (its sources and the shipped models).
SOURCE_FOLDERS = ("generated", "models", "csrc", "codegen", "hierbal_cli", "tests", "studies")
#: Longest name of one folder (the OS's NAME_MAX).
NAME_MAX = 255


def chosen_folder(value, what: str) -> Path:
    """The folder ``value`` given as ``what`` (an option or an environment variable), absolute and
    checked, or :class:`BuildError`: empty, ``~user`` of an unknown user, a deleted current folder,
    a name longer than the OS allows, a symlink loop, or a folder inside hierbal's own sources."""
    text = os.fspath(value)
    if not str(text).strip():
        raise BuildError(f"{what} is empty: give a folder, or leave it out for the default")
    try:
        path = Path(text).expanduser()
    except RuntimeError:
        raise BuildError(
            f"{what} {shown(str(text))}: its ~user is not a known user: give the folder without ~"
        ) from None
    try:
        path = Path(os.path.abspath(path))  # a relative folder means the current one, decided now
    except OSError:
        raise BuildError(
            f"{what} {shown(str(text))}: the current folder no longer exists: change to an "
            "existing folder or give an absolute path"
        ) from None
    long = [c for c in path.parts if len(os.fsencode(c)) > NAME_MAX]
    if long:
        raise BuildError(
            f"{what} {shown(str(text))}: the name {shown(long[0])} is longer than {NAME_MAX} "
            "bytes: choose a shorter one"
        )
    try:
        real = Path(os.path.realpath(path, strict=True))
    except FileNotFoundError:
        real = Path(os.path.realpath(path))  # made when needed
    except OSError as exc:  # a symlink loop, a file where a folder is
        raise BuildError(
            f"{what} {shown(str(text))}: {exc.strerror}: choose another folder"
        ) from None
    root = Path(os.path.realpath(project_root()))
    for name in SOURCE_FOLDERS:
        if real == root / name or (root / name) in real.parents:
            raise BuildError(
                f"{what} {shown(str(text))} is inside hierbal's {name}/: choose a folder outside "
                "hierbal's sources"
            )
    return path


def user_cache_dir() -> Path:
    """``$HIERBAL_CACHE``, else ``$XDG_CACHE_HOME/hierbal``, else ``~/.cache/hierbal``."""
    if os.environ.get(CACHE_ENV):
        return chosen_folder(os.environ[CACHE_ENV], f"${CACHE_ENV}")
    if os.environ.get("XDG_CACHE_HOME"):
        return chosen_folder(os.environ["XDG_CACHE_HOME"], "$XDG_CACHE_HOME") / "hierbal"
    try:
        home = Path.home()
    except (RuntimeError, KeyError):
        raise BuildError(
            "the home folder is unknown: set $HIERBAL_CACHE to a folder for the builds"
        ) from None
    return chosen_folder(home / ".cache", "~/.cache") / "hierbal"


def workspace(robot, build_dir: Path | str | None = None) -> Workspace:
    """The workspace of ``robot``, decided by its TOML and content, never by import-time state.

    - A shipped model (its TOML is ``models/<name>.toml``): the committed sources in
      ``generated/<name>/`` and the build in ``build/<name>/`` of the project.
    - Any other TOML: a per-user cache, ``<cache>/<name>-<hash>/{generated,build}``, keyed by the
      model's content hash (URDF bytes and parsed values, :meth:`RobotModel.content_hash`): a
      user TOML never touches a shipped model's sources, and two TOMLs of one robot that differ
      in content never rebuild each other.
    - ``build_dir`` (``--build-dir``) or ``$HIERBAL_BUILD_DIR``: the build (and, for a model
      outside ``models/``, the generated sources) under ``<dir>/<name>[-<hash>]/``.
    """
    root = project_root()
    name = robot.name
    shipped = robot.config.rebuild_arg == name
    if build_dir is not None:
        chosen = chosen_folder(build_dir, "--build-dir")
    elif os.environ.get(BUILD_DIR_ENV):
        chosen = chosen_folder(os.environ[BUILD_DIR_ENV], f"${BUILD_DIR_ENV}")
    else:
        chosen = None
    if shipped:
        build = chosen / name if chosen else root / "build" / name
        return Workspace(name, root / "generated" / name, build, root, True)
    base = (chosen if chosen else user_cache_dir()) / f"{name}-{robot.content_hash()[:12]}"
    return Workspace(name, base / "generated", base / "build", root, False)
