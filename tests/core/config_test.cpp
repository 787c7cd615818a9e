#include "ragruss/core/config.h"

#include <gtest/gtest.h>

#include "support/test_support.h"

namespace ragruss {
namespace {

struct Inner {
  double depth_mm = 40.0;
  int pixels = 224;
  std::string mode = "fast";
  template <class V>
  void fields(V& v) {
    v("depth_mm", depth_mm, config::positive());
    v("pixels", pixels, config::between(8, 4096));
    v("mode", mode, config::one_of({"fast", "default"}));
  }
};

struct Outer {
  std::string name;
  bool flag = false;
  std::vector<double> weights = {1.0, 2.0};
  Inner probe;
  std::vector<Inner> more;
  template <class V>
  void fields(V& v) {
    v("name", name, config::required);
    v("flag", flag);
    v("weights", weights);
    v("probe", probe);
    v("more", more);
  }
};

std::string error_of(const std::string& yaml, const std::vector<std::string>& sets = {}) {
  return test::error_of([&] {
    auto doc = config::load_string(yaml, "configs/x.yaml");
    config::apply_sets(doc, sets);
    Outer o;
    config::read(doc, o);
  });
}

TEST(Config, ReadsValuesAndKeepsDefaults) {
  auto doc = config::load_string("name: a\nprobe:\n  depth_mm: 30\nmore:\n  - pixels: 64\n", "x.yaml");
  Outer o;
  config::read(doc, o);
  EXPECT_EQ(o.name, "a");
  EXPECT_DOUBLE_EQ(o.probe.depth_mm, 30.0);
  EXPECT_EQ(o.probe.pixels, 224);
  ASSERT_EQ(o.more.size(), 1u);
  EXPECT_EQ(o.more[0].pixels, 64);
}

TEST(Config, WrongTypeNamesFileAndKeyPath) {
  EXPECT_EQ(error_of("name: a\nprobe:\n  depth_mm: deep\n"),
            "configs/x.yaml: probe.depth_mm: expected a number, got \"deep\"");
  EXPECT_EQ(error_of("name: a\nprobe:\n  pixels: 1.5\n"),
            "configs/x.yaml: probe.pixels: expected an integer, got \"1.5\"");
  EXPECT_EQ(error_of("name: a\nflag: maybe\n"), "configs/x.yaml: flag: expected true or false, got \"maybe\"");
  EXPECT_EQ(error_of("name: a\nweights: 3\n"), "configs/x.yaml: weights: expected a list, got \"3\"");
  EXPECT_EQ(error_of("name: a\nprobe: 3\n"), "configs/x.yaml: probe: expected a mapping, got \"3\"");
}

TEST(Config, UnknownKeyIsAnError) {
  const std::string e = error_of("name: a\nprobe:\n  depht_mm: 3\n");
  EXPECT_NE(e.find("configs/x.yaml: probe.depht_mm: unknown key"), std::string::npos) << e;
  EXPECT_NE(e.find("depth_mm"), std::string::npos) << e;
  const std::string list_item = error_of("name: a\nmore:\n  - {}\n  - {bogus: 1}\n");
  EXPECT_NE(list_item.find("more[1].bogus: unknown key"), std::string::npos) << list_item;
}

TEST(Config, MissingRequiredAndOutOfRange) {
  EXPECT_EQ(error_of("flag: true\n"), "configs/x.yaml: name: required value is missing");
  EXPECT_EQ(error_of("name: a\nprobe:\n  depth_mm: -1\n"),
            "configs/x.yaml: probe.depth_mm: value -1 is out of range: expected > 0");
  EXPECT_EQ(error_of("name: a\nprobe:\n  pixels: 5\n"),
            "configs/x.yaml: probe.pixels: value 5 is out of range: expected [8, 4096]");
  EXPECT_EQ(error_of("name: a\nprobe:\n  mode: slow\n"),
            "configs/x.yaml: probe.mode: \"slow\" is not one of: fast, default");
}

TEST(Config, MalformedYamlNamesFileAndLine) {
  const std::string e = error_of("name: a\nprobe: [1, 2\n");
  EXPECT_EQ(e.rfind("configs/x.yaml: malformed YAML at line", 0), 0u) << e;
}

TEST(Config, SetOverridesTakePrecedenceInOrder) {
  auto doc = config::load_string("name: a\nprobe:\n  depth_mm: 30\n", "x.yaml");
  config::apply_set(doc, "probe.depth_mm=35");
  config::apply_set(doc, "probe.depth_mm=36");
  config::apply_set(doc, "weights=[4, 5, 6]");
  config::apply_set(doc, "more.x=1");  // creates a mapping where a list is expected: error at read
  Outer o;
  EXPECT_THROW(config::read(doc, o), Error);
  auto doc2 = config::load_string("name: a\nprobe:\n  depth_mm: 30\n", "x.yaml");
  config::apply_set(doc2, "probe.depth_mm=35");
  config::apply_set(doc2, "probe.depth_mm=36");
  config::apply_set(doc2, "weights=[4, 5, 6]");
  config::read(doc2, o);
  EXPECT_DOUBLE_EQ(o.probe.depth_mm, 36.0);
  EXPECT_EQ(o.weights, (std::vector<double>{4, 5, 6}));
}

TEST(Config, ErrorsFromOverridesNameTheOverride) {
  EXPECT_EQ(error_of("name: a\n", {"probe.depth_mm=deep"}),
            "--set probe.depth_mm=deep: probe.depth_mm: expected a number, got \"deep\"");
  EXPECT_NE(error_of("name: a\n", {"probe.nope=1"}).find("--set probe.nope=1: probe.nope: unknown key"),
            std::string::npos);
  // An unknown mapping that only the --set created: the error is at its top, the origin is the --set.
  EXPECT_NE(error_of("name: a\n", {"nosuch.x=1"}).find("--set nosuch.x=1: nosuch: unknown key"), std::string::npos);
  // A --set below a key the file wrote wrongly does not take the blame for it.
  const std::string from_file = error_of("name: a\nnosuch: 3\n", {"probe.depth_mm=30"});
  EXPECT_NE(from_file.find("nosuch: unknown key"), std::string::npos) << from_file;
  EXPECT_EQ(from_file.find("--set"), std::string::npos) << from_file;
}

TEST(Config, BadSetSyntax) {
  auto doc = config::empty_document();
  EXPECT_THROW(config::apply_set(doc, "novalue"), Error);
  EXPECT_THROW(config::apply_set(doc, "=3"), Error);
  EXPECT_THROW(config::apply_set(doc, "a..b=3"), Error);
  EXPECT_THROW(config::apply_set(doc, "a.b=[1,"), Error);
  EXPECT_THROW(config::apply_set(doc, "a. b=3"), Error);  // a name does not start or end with a space
  EXPECT_THROW(config::apply_set(doc, "a.b .c=3"), Error);
  // A name may hold inner spaces and hyphens: a mapping keyed by the workflow's stage names.
  config::apply_set(doc, "delays.Return completed=2");
  config::apply_set(doc, "delays.Examine CCA-distal=1");
  EXPECT_EQ(doc.root["delays"]["Return completed"].as<int>(), 2);
  EXPECT_EQ(doc.root["delays"]["Examine CCA-distal"].as<int>(), 1);
  EXPECT_EQ(doc.where("delays.Return completed"), "--set delays.Return completed=2");
  try {
    config::apply_set(doc, "novalue");
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("expected key.path=value"), std::string::npos);
  }
}

TEST(Config, RoundTripsThroughYaml) {
  auto doc = config::load_string("name: b\nweights: [0.5]\nmore:\n  - mode: default\n", "x.yaml");
  Outer o;
  config::read(doc, o);
  const YAML::Node node = config::to_yaml(o);
  Outer back;
  config::read(config::load_string(YAML::Dump(node), "resolved.yaml"), back);
  EXPECT_EQ(back.name, "b");
  EXPECT_EQ(back.weights, o.weights);
  ASSERT_EQ(back.more.size(), 1u);
  EXPECT_EQ(back.more[0].mode, "default");
  EXPECT_EQ(back.probe.pixels, 224);
}

TEST(Config, SectionsOfOneDocumentLeaveItUnchanged) {
  const auto doc = config::load_string("a: {x: 1}\nb: {y: 2}\n", "two.yaml");
  const auto a = config::section(doc, "a");
  const auto b = config::section(doc, "b");
  EXPECT_EQ(a.root["x"].as<int>(), 1);
  EXPECT_EQ(b.root["y"].as<int>(), 2);
  EXPECT_TRUE(doc.root["a"].IsMap());
  EXPECT_EQ(doc.root["b"]["y"].as<int>(), 2);
}

TEST(Config, LoadDocumentIsTheFileThenEachSetInOrder) {
  test::TempDir dir;
  test::write_text(dir / "x.yaml", "name: a\nprobe:\n  depth_mm: 30\n");
  const auto doc = config::load_document(dir / "x.yaml", {"probe.depth_mm=35", "probe.depth_mm=36"});
  Outer o;
  config::read(doc, o);
  EXPECT_EQ(o.name, "a");
  EXPECT_DOUBLE_EQ(o.probe.depth_mm, 36.0);
  EXPECT_EQ(doc.where("probe.depth_mm"), "--set probe.depth_mm=36");
  EXPECT_EQ(doc.where("name"), (dir / "x.yaml").string());
  // No file: the defaults, then the --set.
  Outer d;
  config::read(config::load_document("", {"name=b"}), d);
  EXPECT_EQ(d.name, "b");
  EXPECT_DOUBLE_EQ(d.probe.depth_mm, Outer{}.probe.depth_mm);
  // The same messages as load_file and apply_set.
  EXPECT_EQ(test::error_of([] { config::load_document("/nonexistent/file.yaml", {"name=b"}); }),
            "/nonexistent/file.yaml: no such file");
  EXPECT_NE(
      test::error_of([] { config::load_document("", {"novalue"}); }).find("--set novalue: expected key.path=value"),
      std::string::npos);
}

TEST(Config, MissingFileIsOneClearError) {
  try {
    config::load_file("/nonexistent/file.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "/nonexistent/file.yaml: no such file");
  }
}

}  // namespace
}  // namespace ragruss
