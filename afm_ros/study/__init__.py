"""
Batch studies: parameter sweeps and Monte Carlo over embedded runs, on Dask.

:mod:`~afm_ros.study.spec` reads a study file and resolves every run to a validated
configuration; :mod:`~afm_ros.study.engine` runs them (a LocalCluster, a running Dask
cluster, or this process) and keeps finished runs by configuration hash;
:mod:`~afm_ros.study.results` writes the tidy table and the summaries,
:mod:`~afm_ros.study.figures` the figures. Command: ``afm_study STUDY.yaml`` (also
``python -m afm_ros.study``). Pure: no ROS imports.
"""
