% Test only, appended to a copy of peg_and_ring's task.lp: with a ring named pigeon and
% the gripper closed, 13 pigeons sit in 12 holes, one to a hole. That search
% (unsatisfiable) is one clasp does not end in minutes. With the gripper open, or without
% the pigeon ring, nothing changes and the decisions are peg-and-ring's.
#program base.
{ sits(P, H) : H = 1..12 } = 1 :- _universe(pigeon), gripper(closed), P = 1..13.
:- sits(P, H), sits(Q, H), P < Q.
