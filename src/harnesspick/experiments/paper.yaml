# The paper's Table I (Success Rate Comparison): 12 rows, the paper's object counts, and the paper's figures for the
# report (successes / attempts; attempts per primitive: lift, circle, swing, regrasp; null where the paper prints '-').
#   harnesspick experiment run paper [--scale 0.1] [--workers N]     (docs/experiments.md)
# Emptying rows run until the main bin is empty, at most max_attempts per bin. The paper's long-harness emptying rows
# report 20 attempts on 8 objects (16 successes for Ours-A = two bins of 8), read here as two bins of 10 attempts at
# most; the medium rows as one bin each, at most 2 x N attempts (the paper's 28, 18, 38 and 39 fit under it).
# Standard rows: the paper's 30 (medium) or 20 (long) attempts, run as chains of 5 on a bin kept full (each chain a
# unit of work; chain k starts on the shipped bin that a single chain would have reached after 5k attempts).
name: paper
description: "Table I of the paper: Emptying and Standard tasks, medium (rows 1-8) and long (rows 9-12) harnesses"
preset: paper
rows:
  - {harness: medium, task: emptying, method: Lift-G,   n_objects: 15, bins: 1,
     paper: {successes: 15, attempts: 28, lift: 15, circle: null, swing: null, regrasp: null}}
  - {harness: medium, task: emptying, method: Circle-A, n_objects: 15, bins: 1,
     paper: {successes: 15, attempts: 18, lift: 1, circle: 14, swing: null, regrasp: null}}
  - {harness: medium, task: emptying, method: Ours-G,   n_objects: 40, bins: 1,
     paper: {successes: 36, attempts: 38, lift: 10, circle: null, swing: 29, regrasp: 7}}
  - {harness: medium, task: emptying, method: Ours-A,   n_objects: 40, bins: 1,
     paper: {successes: 38, attempts: 39, lift: 17, circle: null, swing: 22, regrasp: 5}}
  - {harness: medium, task: standard, method: Lift-G,   n_objects: 25, attempts: 30,
     paper: {successes: 7, attempts: 30, lift: 7, circle: null, swing: null, regrasp: null}}
  - {harness: medium, task: standard, method: Circle-A, n_objects: 25, attempts: 30,
     paper: {successes: 22, attempts: 30, lift: null, circle: 22, swing: null, regrasp: null}}
  - {harness: medium, task: standard, method: Ours-G,   n_objects: 40, attempts: 30,
     paper: {successes: 25, attempts: 30, lift: 2, circle: null, swing: 28, regrasp: 5}}
  - {harness: medium, task: standard, method: Ours-A,   n_objects: 40, attempts: 30,
     paper: {successes: 26, attempts: 30, lift: 5, circle: null, swing: 19, regrasp: 9}}
  - {harness: long, task: emptying, method: Circle-A, n_objects: 8, bins: 2, max_attempts: 10,
     paper: {successes: 0, attempts: 20, lift: null, circle: null, swing: null, regrasp: null}}
  - {harness: long, task: emptying, method: Ours-A,   n_objects: 8, bins: 2, max_attempts: 10,
     paper: {successes: 16, attempts: 20, lift: null, circle: null, swing: 5, regrasp: 12}}
  - {harness: long, task: standard, method: Circle-A, n_objects: 8, attempts: 20,
     paper: {successes: 0, attempts: 20, lift: null, circle: null, swing: null, regrasp: null}}
  - {harness: long, task: standard, method: Ours-A,   n_objects: 8, attempts: 20,
     paper: {successes: 13, attempts: 20, lift: null, circle: null, swing: 9, regrasp: 10}}
# Table III (Failure Cases in Ours-G/Ours-A and Their Frequencies), as printed.
paper_failure_modes:
  medium: {A: 2/127, B: 1/127, C: 4/127, D: 5/127}
  long: {A: 1/40, B: 2/40, C: 4/40, D: 4/40}
