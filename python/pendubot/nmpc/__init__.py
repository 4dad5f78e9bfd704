"""The nonlinear MPC of issue 20 (docs/nmpc.md), Python reference: one module a job.

problem    Config -> `Ocp` (horizon, weights, bounds, terminal weight), references
dynamics   `Ocp` -> `StageFunctions`: the RK4 shooting map of the augmented state and its
           Jacobians (CasADi, on the project's model)
qp         the OCP-structured QP (`OcpQp`) and its solution (`QpSolution`)
riccati_ipm  `OcpQp` -> `QpSolution`: primal-dual interior point, Riccati on the stages, O(N)
condensed  `OcpQp` -> the condensed dense QP -> DAQP (the fallback to measure against)
rti        the SQP real-time iteration: preparation (shift, linearize, build) and feedback
nlp        the same OCP solved to convergence by IPOPT (the truth for the RTI's gap)
"""
