<!-- Demand of scenarios/city.toml: flows through junction C2 of networks/city (a netgenerate grid), as a user would write them; ocbf-traffic expands them with duarouter. -->
<routes>
  <flow id="we" begin="0" end="3600" vehsPerHour="500" from="A2B2" to="D2E2" departLane="best" departSpeed="max"/>
  <flow id="ew" begin="0" end="3600" vehsPerHour="500" from="E2D2" to="B2A2" departLane="best" departSpeed="max"/>
  <flow id="sn" begin="0" end="3600" vehsPerHour="350" from="C0C1" to="C3C4" departLane="best" departSpeed="max"/>
  <flow id="ns" begin="0" end="3600" vehsPerHour="350" from="C4C3" to="C1C0" departLane="best" departSpeed="max"/>
  <flow id="wn" begin="0" end="3600" vehsPerHour="100" from="A2B2" to="C3C4" departLane="best" departSpeed="max"/>
  <flow id="ws" begin="0" end="3600" vehsPerHour="100" from="A2B2" to="C1C0" departLane="best" departSpeed="max"/>
  <flow id="es" begin="0" end="3600" vehsPerHour="100" from="E2D2" to="C1C0" departLane="best" departSpeed="max"/>
  <flow id="en" begin="0" end="3600" vehsPerHour="100" from="E2D2" to="C3C4" departLane="best" departSpeed="max"/>
  <flow id="sw" begin="0" end="3600" vehsPerHour="80" from="C0C1" to="B2A2" departLane="best" departSpeed="max"/>
  <flow id="se" begin="0" end="3600" vehsPerHour="80" from="C0C1" to="D2E2" departLane="best" departSpeed="max"/>
  <flow id="ne" begin="0" end="3600" vehsPerHour="80" from="C4C3" to="D2E2" departLane="best" departSpeed="max"/>
  <flow id="nw" begin="0" end="3600" vehsPerHour="80" from="C4C3" to="B2A2" departLane="best" departSpeed="max"/>
</routes>
