"""Expert datasets and imitation learning with the online expert (paper 4.6, 5.1).

:mod:`.dataset` makes and reads the datasets, :mod:`.samples` turns expert
trajectories into the policy's inputs, :mod:`.online_expert` rolls the policy
out and collects what to add, :mod:`.train` runs the resumable training and :mod:`.run_files` keeps
the files a resume reads back.
"""
