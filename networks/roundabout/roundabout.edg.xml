<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<edges>
    <edge id="Ein" from="E_in_end" to="Ee" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="Eout" from="Ex" to="E_out_end" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="Nin" from="N_in_end" to="Ne" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="Nout" from="Nx" to="N_out_end" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="Win" from="W_in_end" to="We" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="Wout" from="Wx" to="W_out_end" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="Sin" from="S_in_end" to="Se" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="Sout" from="Sx" to="S_out_end" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="ring_Ex_Ee" from="Ex" to="Ee" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="20.67,-7.52 21.25,-5.69 21.67,-3.82 21.92,-1.92 22.00,0.00 21.92,1.92 21.67,3.82 21.25,5.69 20.67,7.52"/>
    <edge id="ring_Ee_Nx" from="Ee" to="Nx" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="20.67,7.52 19.94,9.30 19.05,11.00 18.02,12.62 16.85,14.14 15.56,15.56 14.14,16.85 12.62,18.02 11.00,19.05 9.30,19.94 7.52,20.67"/>
    <edge id="ring_Nx_Ne" from="Nx" to="Ne" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="7.52,20.67 5.69,21.25 3.82,21.67 1.92,21.92 0.00,22.00 -1.92,21.92 -3.82,21.67 -5.69,21.25 -7.52,20.67"/>
    <edge id="ring_Ne_Wx" from="Ne" to="Wx" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="-7.52,20.67 -9.30,19.94 -11.00,19.05 -12.62,18.02 -14.14,16.85 -15.56,15.56 -16.85,14.14 -18.02,12.62 -19.05,11.00 -19.94,9.30 -20.67,7.52"/>
    <edge id="ring_Wx_We" from="Wx" to="We" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="-20.67,7.52 -21.25,5.69 -21.67,3.82 -21.92,1.92 -22.00,0.00 -21.92,-1.92 -21.67,-3.82 -21.25,-5.69 -20.67,-7.52"/>
    <edge id="ring_We_Sx" from="We" to="Sx" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="-20.67,-7.52 -19.94,-9.30 -19.05,-11.00 -18.02,-12.62 -16.85,-14.14 -15.56,-15.56 -14.14,-16.85 -12.62,-18.02 -11.00,-19.05 -9.30,-19.94 -7.52,-20.67"/>
    <edge id="ring_Sx_Se" from="Sx" to="Se" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="-7.52,-20.67 -5.69,-21.25 -3.82,-21.67 -1.92,-21.92 -0.00,-22.00 1.92,-21.92 3.82,-21.67 5.69,-21.25 7.52,-20.67"/>
    <edge id="ring_Se_Ex" from="Se" to="Ex" numLanes="1" speed="11.0" spreadType="center" priority="3" shape="7.52,-20.67 9.30,-19.94 11.00,-19.05 12.62,-18.02 14.14,-16.85 15.56,-15.56 16.85,-14.14 18.02,-12.62 19.05,-11.00 19.94,-9.30 20.67,-7.52"/>
    <roundabout nodes="Ex Ee Nx Ne Wx We Sx Se" edges="ring_Ex_Ee ring_Ee_Nx ring_Nx_Ne ring_Ne_Wx ring_Wx_We ring_We_Sx ring_Sx_Se ring_Se_Ex"/>
</edges>
