"""The vehicle: constants (:mod:`.params`), the ground-frame dynamics and RK4
(:mod:`.dynamics`), the five thrusters (:mod:`.thrusters`) and the thesis' linear
state-space model (:mod:`.linear`). The lowest stage of the pipeline: it imports no
other stage."""
