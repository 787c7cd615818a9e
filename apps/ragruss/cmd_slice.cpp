// `ragruss slice`: one B-mode frame (and optionally its label frame) of a subject folder as PNG.
#include <cmath>
#include <filesystem>
#include <optional>
#include <string>

#include "cli.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/resources.h"
#include "ragruss/sim/frame_png.h"
#include "ragruss/sim/probe.h"
#include "ragruss/sim/slice.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

namespace {

namespace fs = std::filesystem;

struct SliceArgs {
  std::string subject;
  double z_mm = NAN;
  double rotation_deg = 0.0;
  std::optional<double> lateral_mm;
  std::string probe = "configs/probe/linear.yaml";
  std::string labels_out;
};

void check_png_name(const std::string& flag, const std::string& path) {
  RAGRUSS_CHECK(fs::path(path).extension() == ".png", flag << " " << path << ": the file name must end in .png");
}

void setup(ragruss::app::Command& cmd) {
  static SliceArgs args;
  cmd.app->add_option("--subject", args.subject, "subject folder (volume.mha, labels.mha, annotation.yaml)")
      ->required();
  cmd.app->add_option("--z", args.z_mm, "footprint centre along the vessel, world z, mm")->required();
  cmd.app
      ->add_option("--rotation-deg", args.rotation_deg,
                   "probe rotation about its depth axis (0 transverse, 90 longitudinal)")
      ->capture_default_str();
  cmd.app->add_option("--lateral-mm", args.lateral_mm,
                      "footprint centre, world x, mm (default: the first waypoint's x)");
  cmd.app
      ->add_option("--probe", args.probe,
                   "probe options file, the same as --config (--set probe.key=value overrides it)")
      ->capture_default_str();
  cmd.app->add_option("--labels-out", args.labels_out, "also write the label frame (nearest neighbour ids) as PNG");
  cmd.add_out("output PNG (8-bit grey, rows x columns of the probe)");
  cmd.run = [&cmd] {
    // --config is the probe options file, as --probe (its named flag) is: give it one way.
    RAGRUSS_CHECK(cmd.common.config_file.empty() || cmd.app->count("--probe") == 0,
                  "slice: --config and --probe both name the probe options file: give one");
    const std::string probe_file = cmd.common.config_file.empty() ? args.probe : cmd.common.config_file;
    check_png_name("--out", cmd.common.out);
    if (!args.labels_out.empty()) check_png_name("--labels-out", args.labels_out);
    const ragruss::sim::ProbeOptions probe = ragruss::with_context("loading the probe options", [&] {
      return ragruss::sim::load_probe_options(ragruss::resolve_path(probe_file).string(), cmd.common.sets);
    });
    const ragruss::workflow::Workflow wf = ragruss::workflow::Workflow::load_default();
    const ragruss::volume::Subject subject = ragruss::volume::load_subject(args.subject, wf);
    ragruss::sim::SliceRequest request;
    request.z_mm = args.z_mm;
    request.rotation_deg = args.rotation_deg;
    request.lateral_mm = args.lateral_mm;
    const ragruss::sim::SliceFrame frame = ragruss::sim::slice_subject(subject, probe, request);
    ragruss::sim::write_frame_png(cmd.common.out, frame.image.data(), probe.rows, probe.columns);
    if (!args.labels_out.empty())
      ragruss::sim::write_frame_png(args.labels_out, frame.labels.data(), probe.rows, probe.columns);
    const Eigen::Vector3d p = frame.probe_to_world.translation();
    RAGRUSS_LOG(info, "slice: " << subject.annotation.subject << " at (" << p.x() << ", " << p.y() << ", " << p.z()
                                << ") mm, rotation " << args.rotation_deg << " deg, coverage " << frame.coverage
                                << " -> " << cmd.common.out);
  };
}

const ragruss::app::Registration reg{"slice", "render one probe frame of a subject folder as PNG", setup, 15};

}  // namespace
