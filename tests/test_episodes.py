"""The episode schema: one definition (``EpisodeLog``) that the store, ``learn`` and the CSV
files name through ``ROW_NAMES``, and the one rule for a step's bumps and fallbacks."""

from __future__ import annotations

import numpy as np

from multiadvisor.experiments import store
from multiadvisor.learner.episodes import (
    CSV_COLUMNS, DTYPES, EPISODE_FIELDS, EpisodeLog, ROW_NAMES, as_rows, csv_row, empty_rows, step_counts,
)


def test_every_layer_names_the_fields_of_episode_log():
    assert tuple(ROW_NAMES) == EpisodeLog._fields
    assert store.EPISODE_FIELDS == EPISODE_FIELDS == ("return", "length", "env_steps", "bumps", "fallbacks",
                                                      "correction_fallbacks")
    assert CSV_COLUMNS == ("episode", *EPISODE_FIELDS)
    rows = empty_rows(3)
    assert list(rows) == list(EPISODE_FIELDS) and all(v.shape == (3,) and v.dtype == DTYPES[k] for k, v in rows.items())


def test_a_log_becomes_rows_by_field_and_a_csv_line_by_row():
    log = EpisodeLog(np.array([-3.5, 97.0], np.float32), np.array([4, 3]), np.array([4, 7]), np.array([1, 0]),
                     np.array([2, 0]), np.array([0, 5]))
    rows = as_rows(log)
    assert rows["return"].tolist() == [-3.5, 97.0] and rows["length"].tolist() == [4, 3]
    assert rows["correction_fallbacks"].tolist() == [0, 5]
    assert as_rows(log, 1)["env_steps"].tolist() == [4]
    assert csv_row(2, rows, 1) == [2, "97", 3, 7, 0, 0, 5]
    assert csv_row(1, rows, 0) == [1, "-3.5", 4, 4, 1, 2, 0]


def test_a_bump_is_an_unchanged_observation_that_does_not_terminate():
    assert step_counts(5, 5, False, False) == (1, 0)
    assert step_counts(5, 5, True, False) == (0, 0)  # the goal: the episode ends, no wall was hit
    assert step_counts(5, 6, False, True) == (0, 1)
    assert step_counts(np.array([0.5, 1.0]), np.array([0.5, 1.0]), False, False) == (1, 0)  # vector observations
    assert step_counts(np.array([0.5, 1.0]), np.array([0.5, 2.0]), False, False) == (0, 0)
