"""Collect depth frames + target_camera labels from ArmEnv(grasp) under smooth random torques with a weak pull home."""
import os, time, math, sys
os.environ["OMP_NUM_THREADS"]="1"
import numpy as np, warp as wp
from arm_warp.sim.config import EnvConfig, SensorConfig
from arm_warp.sim.env import ArmEnv
from arm_warp.sim import tasks
N = int(sys.argv[1]) if len(sys.argv)>1 else 32
STEPS = int(sys.argv[2]) if len(sys.argv)>2 else 1250
env = ArmEnv(EnvConfig(task="grasp", episode_length_s=5.0, seed=7, sensors=SensorConfig(camera_rgb=False)), N, device="cpu")
sb = env.model.shape_body.numpy(); tb = env.scene.target_body.numpy()
TX, TY = math.tan(math.radians(57/2)), math.tan(math.radians(43/2))
home = np.array(tasks.HOME_Q, np.float32)
rng = np.random.default_rng(0)
ou = np.zeros((N,6),np.float32)
a = np.zeros((N,9),np.float32); a[:,6:9]=1/3
D,T,OCC,PIX,CEN,WID,EP,STEP=[],[],[],[],[],[],[],[]
t0=time.time()
for k in range(STEPS):
    pattern = env._sensor_pattern()
    p = env.proprio.numpy()
    q, qd = p[:,:6], p[:,6:12]
    ou += 0.05*(-ou) + 0.5*math.sqrt(2*0.05)*rng.normal(size=(N,6)).astype(np.float32)  # OU, tau=20 steps, std 0.5
    a[:,:6] = np.clip(ou - 1.5*(q-home) - 0.1*qd, -1, 1)
    env.step(wp.array(a,dtype=float,device="cpu"))
    if not any(c for _,c,_ in pattern):
        continue
    o = env.observations()
    si = env.camera.shape_index.numpy().astype(np.int64)
    body = np.where(si < len(sb), sb[np.clip(si,0,len(sb)-1)], -2)
    mask = body == tb[:,None,None]
    ys = np.arange(mask.shape[1])[None,:,None]; xs = np.arange(mask.shape[2])[None,None,:]
    cnt = mask.sum((1,2))
    cen = np.stack([(mask*xs).sum((1,2))/np.maximum(cnt,1), (mask*ys).sum((1,2))/np.maximum(cnt,1)],1)
    D.append(o["depth"].numpy()[:,0].astype(np.float16)); T.append(o["target_camera"].numpy().copy())
    OCC.append(env.occlusion.numpy().copy()); PIX.append(cnt); CEN.append(cen); WID.append(np.arange(N))
    EP.append(env.episode.numpy().copy()); STEP.append(env.episode_step.numpy().copy())
    if k%50==0: print(k, f"{time.time()-t0:.0f}s", "inview(px>0)", (cnt>0).mean(), flush=True)
tc = np.concatenate(T)
x,y,z = tc[:,0],tc[:,1],tc[:,2]
u = x/np.maximum(-z,1e-6)/TX; v = y/np.maximum(-z,1e-6)/TY
inview = (z<0)&(np.abs(u)<1)&(np.abs(v)<1)
np.savez("/tmp/probe/frames.npz", depth=np.concatenate(D), target=tc, occlusion=np.concatenate(OCC),
         target_px=np.concatenate(PIX), centroid=np.concatenate(CEN), world=np.concatenate(WID),
         episode=np.concatenate(EP), episode_step=np.concatenate(STEP), inview=inview,
         proj=np.stack([(u+1)/2*80-0.5,(1-v)/2*60-0.5],1))
print("saved", len(tc), "inview", inview.mean(), "visible px>0", (np.concatenate(PIX)>0).mean(), f"{time.time()-t0:.0f}s")
