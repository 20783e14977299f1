// File: envs/lbf/lbf_expert.h
//
// The scripted LBF expert (docs/envs.md, 'LBF (`envs/lbf/`)'): a centralised
// oracle over the full LbfEnv state that assigns coalitions of agents to foods,
// walks them to reserved cells next to the food and makes them LOAD on the same
// step.
//
//  * Commitment: a coalition (food, agents, one reserved 4-neighbour cell
//    each) stays committed until its food is eaten. Free agents are assigned
//    greedily: over all uncommitted foods, the cheapest coalition of free
//    agents with level sum >= food level (cost = the largest BFS distance of a
//    member to its cell, moving around uneaten food; ties: fewer members, then
//    smaller distance sum, then lower food index) is committed first.
//  * Movement: in agent index order each agent takes a shortest-path step to
//    its cell that is legal under the mask and not the target of a
//    lower-index agent; equal options are broken with the Rng. An agent stuck
//    for 2 steps takes a random legal side step. Idle agents NOOP, stepping off
//    reserved cells.
//  * LOAD is issued by all members once every member stands on its cell.
//
// Owns per-episode scratch sized at Reset. Not thread-safe.
#ifndef MTMARL_ENVS_LBF_LBF_EXPERT_H_
#define MTMARL_ENVS_LBF_LBF_EXPERT_H_

#include <memory>

#include "envs/core/policy.h"

namespace mtmarl::envs::lbf {

// REQUIRES: Act/Reset are called with an LbfEnv (else every action is NOOP).
std::unique_ptr<Policy> MakeLbfExpert();

}  // namespace mtmarl::envs::lbf

#endif  // MTMARL_ENVS_LBF_LBF_EXPERT_H_
