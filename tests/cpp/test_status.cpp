#include <gtest/gtest.h>

#include <set>
#include <string>

#include "rangeguard/status.hpp"

using rangeguard::Status;

TEST(Status, NamesAreUniqueAndKnown) {
  std::set<std::string> names;
  for (Status s : rangeguard::kAllStatuses) {
    std::string name = rangeguard::to_string(s);
    EXPECT_NE(name, "unknown");
    EXPECT_TRUE(names.insert(name).second) << name;
  }
  EXPECT_EQ(names.size(), rangeguard::kAllStatuses.size());
}

TEST(Status, SignConvention) {
  EXPECT_EQ(static_cast<int>(Status::Solved), 0);
  for (Status s : rangeguard::kAllStatuses) {
    bool usable = s == Status::Solved || s == Status::SolvedRegularized || s == Status::Relaxed;
    EXPECT_EQ(rangeguard::is_success(s), usable) << rangeguard::to_string(s);
  }
}
