// Listing the training / benchmark images of qdslam-vocab's inputs.
#include <algorithm>

#include "commands.hpp"
#include "core/base/error.hpp"

namespace qdslam::vocab {

namespace fs = std::filesystem;

namespace {

bool is_image(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  const std::string name = p.filename().string();
  return (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp" || ext == ".tif" || ext == ".tiff") &&
         name.find("mask") == std::string::npos;
}

}  // namespace

std::vector<fs::path> list_images(const std::vector<std::string>& inputs) {
  std::vector<fs::path> all;
  for (const std::string& in : inputs) {
    fs::path dir = in;
    if (!fs::is_directory(dir)) throw IoError(in + ": not a folder");
    if (fs::is_directory(dir / "frames")) dir /= "frames";
    std::vector<fs::path> here;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_regular_file() && is_image(e.path())) here.push_back(e.path());
    if (here.empty()) throw IoError(dir.string() + ": no images (png, jpg, bmp, tif) in the folder");
    std::sort(here.begin(), here.end());
    all.insert(all.end(), here.begin(), here.end());
  }
  return all;
}

}  // namespace qdslam::vocab
