# Station keeping with a DVL and an acoustic position fix: horizontal position becomes
# observable (with the thesis' suite alone x and y drift; see the estimators' report).
task: StationKeeping
observation: filtered
estimator: kf
sensors: positioning
