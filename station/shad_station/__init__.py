"""The experiment station: the operator display of Fig. 9a and the study runner.

``shad_station.display`` serves the display page on 127.0.0.1 and feeds it from
a running diagram's telemetry; ``shad_station.study`` walks a subject through
the Table III procedure and stores each trial.
"""
