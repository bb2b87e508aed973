"""What the laws share: one implementation of each concept, the laws' differences as named parameters.

==================  =============================================  ===============================================
module              concept                                        used by
==================  =============================================  ===============================================
:mod:`.headway`     the Eq. 12 headway ``S`` (three forms)         every law, ``ControllerConfig.headway``
:mod:`.prediction`  the leader's predicted motion                  mpc-qp, mpc-nlp, minjerk, do-mpc
:mod:`.horizon`     reaching time, stage grid, terminal stiffness  mpc-qp, mpc-nlp, minjerk, do-mpc
:mod:`.engagement`  when an approach (re)engages                   mpc-nlp (mpc-qp: the same rule inline)
:mod:`.memory`      the missing-leader memory, ``LeaderStatus``    mpc-qp, mpc-nlp
:mod:`.commands`    the clip and the braking law                   mpc-qp, mpc-nlp, minjerk, do-mpc, the shield
:mod:`.compiled`    compiled functions called without dispatch     mpc-qp, the shield
==================  =============================================  ===============================================

Each module's docstring lists what each law passes. No module here imports a
controller, a solver or CasADi.
"""
