// Fuzz target: the image inputs of `avmbench process` and of the pipeline. The
// bytes are decoded as a camera image file (DecodeCameraImage, as `process`
// reads them) and handed
// with three good images to the stitcher and to the whole pipeline; a wrong size
// or type must be a clear error, anything else must run.
#include <exception>


#include "core/birdseye/stitcher.h"
#include "core/camera/rig.h"
#include "core/io/image_input.h"
#include "core/pipeline/pipeline.h"

namespace {

struct Setup {
  avm::BevRig rig;
  avm::BevGeometry bev;
  std::array<cv::Mat, 4> good;
};

const Setup& Get() {
  static const Setup s = [] {
    Setup out;
    const avm::Rig rig = avm::DefaultRig().Scaled(0.25);
    out.rig = avm::MakeBevRig(rig);
    out.bev = avm::DefaultBev(rig);
    out.bev.m_per_px = 0.04;
    for (avm::CameraId id : avm::kAllCameras) {
      const auto& lens = rig.camera(id).lens;
      out.good[avm::Index(id)] = cv::Mat(lens.height, lens.width, CV_8UC3);
      cv::randu(out.good[avm::Index(id)], cv::Scalar::all(0), cv::Scalar::all(255));
    }
    return out;
  }();
  return s;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const Setup& s = Get();
  std::string why;
  const cv::Mat image = avm::DecodeCameraImage(std::vector<uint8_t>(data, data + size), &why);
  if (image.empty()) return 0;  // `process` names the file and says why
  std::array<cv::Mat, 4> images = s.good;
  images[avm::Index(avm::CameraId::kLeft)] = image;
  try {
    const avm::BevStitcher stitcher(s.rig, s.bev);
    (void)stitcher.Stitch(images);
  } catch (const std::invalid_argument&) {
  }
  try {
    avm::Pipeline pipeline(s.rig, s.bev, avm::PipelineOptions{});
    avm::FrameInput input;
    input.images = images;
    (void)pipeline.Process(input);
    input.t_s = 0.1;
    (void)pipeline.Process(input);
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
