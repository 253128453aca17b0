"""Open3D's frame-to-frame RGB-D odometry (t.pipelines.odometry.rgbd_odometry_multi_scale) on a
7-Scenes-layout folder or a ScanNet exported-frames folder (`svseg render`/`synth` write one): the peer for `svseg fuse --track`. Chains each frame's motion onto the
previous estimate from the first frame's ground-truth pose and writes a TUM trajectory
(timestamps = frame indices) for `svseg eval-trajectory`; prints ms per frame pair.
usage: open3d_odometry.py DIR --out FILE [--frames 100] [--method point_to_plane|hybrid|intensity]
Environment: ../shared/peers/setup.sh (open3d-cpu 0.20); run with OMP_NUM_THREADS=2."""
import argparse, glob, os, time
import numpy as np
import open3d as o3d
import open3d.core as o3c


def quaternion(r):
    """x, y, z, w of rotation matrix r (Shepperd's method)."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        return [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (r[j, i] + r[i, j]) / s
    q[k] = (r[k, i] + r[i, k]) / s
    q[3] = (r[k, j] - r[j, k]) / s
    return q


ap = argparse.ArgumentParser()
ap.add_argument('dir'); ap.add_argument('--out', required=True)
ap.add_argument('--frames', type=int, default=100)
ap.add_argument('--method', default='point_to_plane', choices=['point_to_plane', 'hybrid', 'intensity'])
ap.add_argument('--depth-max', type=float, default=3.0)
a = ap.parse_args()
method = {'point_to_plane': o3d.t.pipelines.odometry.Method.PointToPlane,
          'hybrid': o3d.t.pipelines.odometry.Method.Hybrid,
          'intensity': o3d.t.pipelines.odometry.Method.Intensity}[a.method]
scannet = os.path.isdir(os.path.join(a.dir, 'depth'))
if scannet:
    K = np.loadtxt(os.path.join(a.dir, 'intrinsic', 'intrinsic_depth.txt'))[:3, :3]
    frames = sorted(glob.glob(os.path.join(a.dir, 'depth', '*.png')),
                    key=lambda f: int(os.path.basename(f)[:-4]))[:a.frames]
    colour_of = lambda f: f.replace('/depth/', '/color/').replace('.png', '.jpg')
    pose_of = lambda f: f.replace('/depth/', '/pose/').replace('.png', '.txt')
else:
    K = np.loadtxt(os.path.join(a.dir, 'camera-intrinsics.txt'))
    frames = sorted(glob.glob(os.path.join(a.dir, 'frame-*.depth.png')))[:a.frames]
    colour_of = lambda f: f.replace('.depth.png', '.color.jpg')
    pose_of = lambda f: f.replace('.depth.png', '.pose.txt')
K = o3c.Tensor(K, o3c.float64)
images = []
for f in frames:
    d = o3d.t.io.read_image(f)
    c = o3d.t.io.read_image(colour_of(f))
    if c.rows != d.rows or c.columns != d.columns:
        c = c.resize(d.columns / c.columns)
    c = c.as_tensor().to(o3c.float32) / 255.0
    images.append(o3d.t.geometry.RGBDImage(o3d.t.geometry.Image(c), d))
T = np.loadtxt(pose_of(frames[0]))
poses, seconds = [T], 0.0
criteria = [o3d.t.pipelines.odometry.OdometryConvergenceCriteria(n) for n in (10, 5, 3)]
for i in range(1, len(images)):
    t0 = time.perf_counter()
    r = o3d.t.pipelines.odometry.rgbd_odometry_multi_scale(
        images[i], images[i - 1], K, o3c.Tensor(np.eye(4)), 1000.0, a.depth_max, criteria, method)
    seconds += time.perf_counter() - t0
    poses.append(poses[-1] @ r.transformation.numpy())  # source i -> target i-1
with open(a.out, 'w') as out:
    out.write('# timestamp tx ty tz qx qy qz qw (camera-to-world)\n')
    for i, p in enumerate(poses):
        q = quaternion(p[:3, :3])
        out.write('%d %.6f %.6f %.6f %.7f %.7f %.7f %.7f\n' % (i, p[0, 3], p[1, 3], p[2, 3], *q))
print('open3d %s rgbd_odometry_multi_scale %s: %d frames, %.2f ms per pair -> %s'
      % (o3d.__version__, a.method, len(images), 1000 * seconds / max(1, len(images) - 1), a.out))
