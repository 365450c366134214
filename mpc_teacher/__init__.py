"""The optimal-control teacher: a CasADi DCM step QP for footsteps and timing, a qpsolvers
whole-body QP on the Pinocchio model, joint-angle targets through the contract."""
