% Test only, appended to peg_and_ring.lp: with a ring named pigeon and the gripper closed,
% 13 pigeons sit in 12 holes, one to a hole. That search (unsatisfiable) is one clasp does
% not end in minutes: 20 s measured without an answer. With the gripper open, or without
% the pigeon ring, nothing changes and the decisions are peg-and-ring's.
#program base.
{ sits(P, H) : H = 1..12 } = 1 :- named(pigeon), gripper(closed), P = 1..13.
:- sits(P, H), sits(Q, H), P < Q.
