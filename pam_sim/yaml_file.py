"""Reading a YAML file with a one-line error: the file, where and what is wrong."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

__all__ = ['YamlFileError', 'read_yaml', 'yaml_problem']


class YamlFileError(ValueError):
    """A file is not YAML text (one line: the file, then where and what is wrong)."""

    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f'{path}: {problem}')
        self.path = path
        self.problem = problem


def _mark(mark: Any) -> str:
    return '' if mark is None else f'line {mark.line + 1}, column {mark.column + 1}'


def yaml_problem(error: yaml.YAMLError) -> str:
    """
    Say in one line where and what ``error`` is (PyYAML's own text takes up to 8 lines).

    E.g. ``line 2, column 2: expected ',' or ']', but got ':' (while parsing a flow sequence
    from line 1, column 4)``; lines and columns count from 1, as editors do.
    """
    if not isinstance(error, yaml.MarkedYAMLError) or not error.problem:
        return ' '.join(str(error).split())
    where = _mark(error.problem_mark)
    text = f'{where}: {error.problem}' if where else error.problem
    if error.context:
        since = _mark(error.context_mark)
        text += f' ({error.context}{f" from {since}" if since else ""})'
    return ' '.join(text.split())


def read_yaml(path: Path | str) -> Any:
    """
    Return the document of the YAML file ``path``.

    Raises
    ------
    OSError
        The file cannot be read.
    YamlFileError
        It is not UTF-8 text, or not valid YAML (:func:`yaml_problem` says where).

    """
    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except UnicodeDecodeError as err:
        raise YamlFileError(path, f'not a text file (byte {err.start} is not UTF-8)') from None
    except yaml.YAMLError as err:
        raise YamlFileError(path, f'not valid YAML: {yaml_problem(err)}') from None
