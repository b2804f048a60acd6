#!/usr/bin/python3
"""Additive ray casting of a MetaImage volume with VTK 9.1 (a peer of fwvr).

vtkFixedPointVolumeRayCastMapper, additive blend, trilinear sampling, parallel
projection, one thread, off screen (run under xvfb-run). Writes a float image
(.pfm, bottom row first as PFM requires; rows top-first in memory like
fwvr::Image) whose pixel (c, r) is the ray through (c - M/2) s u + (r - M/2) s v
along d: the fwvr geometry convention (common/geometry.h).

Camera: direction of projection d, view up -v (fwvr's v points down the rows),
so screen right = d x (-v) = u. Parallel scale M s / 2. VTK puts pixel i's
centre at (i + 1/2 - M/2) s from the focal point, fwvr at (i - M/2) s: the
focal point is moved by -s/2 along u and -s/2 along v. VTK's rows come bottom
first and are flipped. Intensity: the additive mapper sums opacity-weighted
samples into an 8-bit frame buffer, so the opacity ramp is scaled to put the
largest expected line integral (--peak) at 0.9; the gain is then fitted by
least squares in the comparison (peers.sh), never assumed.

usage: vtk_drr.py VOLUME.mha OUT.pfm --size M --pixel S --d x,y,z --u x,y,z --v x,y,z
       --peak P [--sample 0.5] [--repeats 5]   (prints: ms per render, median)
"""

import argparse
import statistics
import sys
import time

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy


def vec(text):
    return [float(x) for x in text.split(",")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("volume")
    ap.add_argument("out")
    ap.add_argument("--size", type=int, required=True)
    ap.add_argument("--pixel", type=float, required=True)
    ap.add_argument("--d", type=vec, required=True)
    ap.add_argument("--u", type=vec, required=True)
    ap.add_argument("--v", type=vec, required=True)
    ap.add_argument("--peak", type=float, required=True)
    ap.add_argument("--sample", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()

    reader = vtk.vtkMetaImageReader()
    reader.SetFileName(a.volume)
    reader.Update()
    lo, hi = reader.GetOutput().GetScalarRange()

    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputConnection(reader.GetOutputPort())
    mapper.SetBlendModeToAdditive()
    mapper.SetNumberOfThreads(1)
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetSampleDistance(a.sample)
    mapper.SetImageSampleDistance(1.0)

    k = 0.9 / a.peak  # opacity per unit density per unit length
    opacity = vtk.vtkPiecewiseFunction()
    opacity.AddPoint(min(lo, 0.0), 0.0)
    opacity.AddPoint(hi, k * hi)
    colour = vtk.vtkColorTransferFunction()
    colour.AddRGBPoint(min(lo, 0.0), 1, 1, 1)
    colour.AddRGBPoint(hi, 1, 1, 1)
    prop = vtk.vtkVolumeProperty()
    prop.SetScalarOpacity(opacity)
    prop.SetColor(colour)
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()
    prop.SetScalarOpacityUnitDistance(1.0)
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)

    ren = vtk.vtkRenderer()
    ren.AddVolume(volume)
    ren.SetBackground(0, 0, 0)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.SetSize(a.size, a.size)
    win.AddRenderer(ren)

    s, d, u, v = a.pixel, np.array(a.d), np.array(a.u), np.array(a.v)
    focal = -0.5 * s * u - 0.5 * s * v
    cam = ren.GetActiveCamera()
    cam.ParallelProjectionOn()
    cam.SetFocalPoint(*focal)
    cam.SetPosition(*(focal - 1000.0 * d))
    cam.SetViewUp(*(-v))
    cam.SetParallelScale(a.size * s / 2)
    ren.ResetCameraClippingRange()

    win.Render()  # warm-up: textures, first allocation
    times = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        win.Render()
        times.append((time.perf_counter() - t0) * 1000)

    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()
    grab.Update()
    img = grab.GetOutput()
    w, h, _ = img.GetDimensions()
    rgb = vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)
    grey = rgb[::-1, :, 0].astype(np.float32) / 255.0 / k  # bottom-first -> top-first; undo the ramp
    with open(a.out, "wb") as f:
        f.write(b"Pf\n%d %d\n-1\n" % (w, h))
        f.write(np.ascontiguousarray(grey[::-1]).astype("<f4").tobytes())
    print(f"{statistics.median(times):.1f}")


if __name__ == "__main__":
    sys.exit(main())
