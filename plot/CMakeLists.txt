# goat_plot: figures as PNG (OpenCV core, imgproc, imgcodecs); depends on game's error types only.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
goat_add_library(goat_plot
  SOURCES
    plot.cc
  DEPS goat_game opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(goat_plot SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
