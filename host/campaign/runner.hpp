#pragma once
// `segforce campaign FILE`: runs a campaign's members, batched, resumable, shardable.
//
// Batching: members whose cells can share an engine (host/run/intruder.hpp: can_share_engine)
// run together, up to a member and a particle limit per batch. Within a batch, members with the
// same bed (same cell, seed and flow; they differ only in the intruder) share phase A, which is
// exact: the bed's trajectory does not depend on what is later inserted into it. Phase B has one
// system per member; a member that finishes early is written at once and its system keeps
// stepping, ignored, until the last member of its batch is done (at most the time limit).
//
// Resume: a member is done when its file exists, is complete (written as .part, renamed when
// complete) and carries the member's key (a hash of its resolved case). Done members are read,
// not run; cut-off ones (only a .part) and failed ones are run again.
#include "host/campaign/campaign.hpp"
#include "host/campaign/table.hpp"

#include <cstdio>
#include <string>

namespace segforce {

struct CampaignOptions {
  Shard shard;
  std::size_t max_members = 0;  // per batch; 0: 16 on a host backend, 512 on a device
  long max_particles = 0;       // per batch; 0: 400,000 on a host backend, 20,000,000 on a device
  // Per batch, the fastest lid (u_w = gammadot H) over the slowest is at most this (>= 1). Phase B
  // gives a faster lid's system a larger skin (numerics.skin_speed_exponent: 4^(2/3) = 2.5 times
  // the case's at this default), so that it does not set the batch's rebuild pace; the ratio bounds
  // how large those skins, and so their neighbour lists, grow. (Before the skins followed the lids'
  // speeds the default was 1.5.)
  double speed_ratio = 4.0;
  bool progress = true;
  bool dry_run = false;         // print the members and the batches, run nothing
  std::string output;           // the table (default: campaign.output, with .shard-K-of-N for a shard)
  std::FILE* log = stdout;
  // Test only (CampaignWorkers.* in tests/test_campaign.cpp): after writing this many finished
  // member files the process kills itself with SIGKILL, as the OOM killer or a lost node would,
  // leaving the rest of its batch cut off. Set by `segforce campaign` from
  // SEGFORCE_TEST_WORKER_DIE_AFTER for worker 1's first attempt only (host/campaign/workers.hpp).
  std::size_t test_die_after = 0;
  // Test only (CampaignRun.AFailingBatchIsHalvedUntilItsMembersRun): a batch of more members than
  // this throws as it starts, as one too large for the device would; 0: never.
  std::size_t test_fail_batches_over = 0;
  // Test only (CampaignRun.AMemberThatSinksEveryBatchIsRecordedFailedAlone): any batch that holds
  // the member of index test_sink_member - 1 throws as it starts, alone too; 0: none.
  std::size_t test_sink_member = 0;
};

struct CampaignRun {
  ResultsTable table;
  std::string table_path;
  std::size_t in_shard = 0, already_done = 0, ran = 0, failed = 0, batches = 0;
  double wall_s = 0;
  long long particle_steps = 0;  // measurement and shear steps summed over the batches' systems
};

CampaignRun run_campaign(const Campaign& c, const CampaignOptions& o);

// Where a failed batch's unfinished members are cut in two (run_campaign runs each part as a batch
// of its own, and so on): `bed` holds each member's bed, members of one bed next to each other.
// The bed boundary nearest the middle, if it lies between a quarter and three quarters of the way
// (a bed cut in two is sheared in both parts: the same bits, twice the work), else the middle.
// Returns the size of the first part: in [1, n - 1] for n >= 2; n for n < 2.
std::size_t halving_cut(const std::vector<std::size_t>& bed);

// The table of a shard from the member files alone (nothing is run).
ResultsTable collect_campaign(const Campaign& c, const Shard& shard = {});

// Where the table of a shard goes: OUTPUT, or OUTPUT without .h5 + ".shard-K-of-N.h5".
std::string campaign_table_path(const Campaign& c, const Shard& shard, const std::string& override_path = "");
// TABLE without .h5 + ".shard-K-of-N.h5" (TABLE itself for the whole campaign).
std::string shard_table_path(const std::string& table, const Shard& shard);

// A Slurm job-array script running the campaign in `shards` parts, one GPU each, and the merge.
std::string slurm_script(const Campaign& c, int shards, const std::string& exe);

}  // namespace segforce
